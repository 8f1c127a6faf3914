"""HTTP mission scripting for the mluas co-simulation server.

`Client` wraps the server's `/api/v1` routes; `ProblemError` is what a refused request raises.
"""

from .client import Client, Event, ProblemError, WaitTimeout

__all__ = ["Client", "Event", "ProblemError", "WaitTimeout"]
__version__ = "0.3.0"
