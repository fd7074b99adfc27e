"""The tools on top of the env: ``follow-tune`` (Optuna), ``follow-eval``, ``follow-train``
(stable-baselines3) and ``follow-play``.

They need the simulator and the tuner's libraries, which the bare ``pip install follow-env``
(the controller alone) leaves out: importing this package without them raises an
``ImportError`` that names the missing modules and the extra that brings them.
"""

from __future__ import annotations

from importlib.util import find_spec

_EXTRA_OF = {"gymnasium": "sim", "pymunk": "sim", "pyrvo": "sim", "optuna": "tune",
             "scipy": "tune", "matplotlib": "tune"}
"""module the tools import -> the extra of follow-env that installs it"""

_missing = [name for name in _EXTRA_OF if find_spec(name) is None]
if _missing:
    _extras = sorted({_EXTRA_OF[name] for name in _missing} | {"tune"})
    raise ImportError(f"follow-env's tools need {', '.join(_missing)}: pip install "
                      f"'follow-env[{','.join(_extras)}]' (follow-train also needs the rl "
                      "extra)")
