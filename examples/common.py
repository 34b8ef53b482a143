"""What the examples start from: a campaign of the virtual tunnel and a model trained on it.

Each example takes ``--data DIR`` (a campaign folder, e.g. from `tusk tunnel simulate`) and
``--model FILE`` (from `tusk train`); without them it generates the quick paper campaign and
trains a small Affine Sym model here (about 20 s on two cores). ``--quick`` (or the environment
variable ``TUSK_EXAMPLES_QUICK=1``, which the test suite sets) shortens everything else.

Every example that allocates or flies takes ``--controller FILE`` (`tusk controller init`
writes one): the controller set-up, :class:`tusk.controller.ControllerSetup`, that `tusk track`
and `tusk onboard --controller FILE` fly; without it the default set-up, theirs without one.
"""

from __future__ import annotations

import argparse
import os
import warnings
from pathlib import Path


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--data", type=Path, help="campaign folder (default: generate the quick one)")
    p.add_argument("--model", type=Path, help="model file (default: train a small one here)")
    p.add_argument(
        "--quick", action="store_true", help="the fast mode (also TUSK_EXAMPLES_QUICK=1)"
    )
    p.add_argument(
        "--controller",
        type=Path,
        metavar="FILE",
        help="controller set-up (TOML, `tusk controller init`); default the built-in one",
    )
    return p


def parse(p: argparse.ArgumentParser, argv=None) -> argparse.Namespace:
    args = p.parse_args(argv)
    args.quick = args.quick or os.environ.get("TUSK_EXAMPLES_QUICK") == "1"
    return args


def controller_setup(args):
    """The controller set-up flown: ``--controller FILE``, else the default (what `tusk track`
    and `tusk onboard` fly without one)."""
    from tusk.controller import ControllerSetup

    if args.controller is None:
        return ControllerSetup()
    return ControllerSetup.from_toml(args.controller)


def campaign_and_model(args):
    """(campaign, model) from ``--data`` / ``--model``, else generated and trained here."""
    from tusk.errors import TuskWarning
    from tusk.learning import TrainConfig, fit, load_model
    from tusk.runs import read_campaign

    if args.data is not None:
        campaign = read_campaign(args.data)
    else:
        from tusk.tunnel import simulate_campaign

        print("generating the quick paper campaign in the virtual tunnel ...")
        campaign = simulate_campaign("paper", quick=True, seed=0, quiet=True)
    if args.model is not None:
        return campaign, load_model(args.model)
    print("training a small Affine Sym model ...")
    with warnings.catch_warnings():  # a few samples without a flow estimate are left out
        warnings.simplefilter("ignore", TuskWarning)
        config = TrainConfig(width=16, max_epochs=15, patience=5) if args.quick else None
        return campaign, fit(campaign, "affine-sym", seed=0, quiet=True, config=config)
