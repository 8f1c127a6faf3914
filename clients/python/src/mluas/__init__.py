"""The mluas simulator in Python.

- `Simulation`, `run`, `inspect` and `ConfigError`: the pure core (`mluas-sim`) stepped natively in
  this process, from the server's configuration file, as `mluas-server run` steps it.
- `Client`: HTTP mission scripting for a running `mluas-server serve`; `ProblemError` is what a
  refused request raises.
"""

from ._native import ConfigError, Simulation, inspect, run
from .client import Client, Event, ProblemError, WaitTimeout

__all__ = ["Client", "ConfigError", "Event", "ProblemError", "Simulation", "WaitTimeout", "inspect", "run"]
__version__ = "0.3.0"
