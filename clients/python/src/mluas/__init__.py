"""The mluas simulator in Python.

- `Simulation`, `run`, `inspect`, `allocate` and `ConfigError`: the pure core (`mluas-sim`) stepped
  natively in this process, from the server's configuration file, as `mluas-server run` steps it.
- `mluas.gym` (Gymnasium's `mluas/Swoop-v0` and its vector form) and `mluas.pettingzoo` (the four
  MAVs as agents): the swoop as a learning task, each imported on its own (they need `gymnasium`,
  `pettingzoo`).
- `Client`: HTTP mission scripting for a running `mluas-server serve`; `ProblemError` is what a
  refused request raises.
"""

from ._native import ConfigError, Simulation, allocate, inspect, run
from .client import Client, Event, ProblemError, WaitTimeout

__all__ = ["Client", "ConfigError", "Event", "ProblemError", "Simulation", "WaitTimeout", "allocate", "inspect", "run"]
__version__ = "0.3.0"
