"""tusk: sensing-to-control for small fixed-wing aircraft.

Five-hole probe calibration, control-affine wrench models with a left/right symmetry prior, QP
control allocation with position and rate limits, an onboard serial loop, and a virtual wind
tunnel to test all of it on. Heavy parts (torch, solver backends, pyserial, matplotlib) are
imported only by the subpackages that need them.
"""

__version__ = "0.1.0"

from .errors import TuskError  # noqa: E402
from .runs import CONVENTIONS, Campaign, Run, read_campaign, read_run, write_campaign, write_run  # noqa: E402

__all__ = [
    "__version__",
    "CONVENTIONS",
    "Campaign",
    "Run",
    "TuskError",
    "read_campaign",
    "read_run",
    "write_campaign",
    "write_run",
]
