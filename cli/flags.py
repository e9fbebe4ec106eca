"""The one mapping from the library's setting names to the command-line flags that set them.

Library messages quote the settings they name in backquotes (`zipped`, `about`), as a Python caller passes them;
the command line shows its flags instead (--zip, --about) wherever it reports an error (holocon.cli.app.describe).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import TypeVar

from holocon.errors import HoloconError

E = TypeVar("E", bound=HoloconError)

# library setting (as its messages quote it) -> the command-line flag that sets it
FLAGS: Mapping[str, str] = {
    "mu": "--mu",
    "parameters": "--set",
    "initial": "--initial",
    "about": "--about",
    "floquet": "--floquet",
    "zipped": "--zip",
    "random": "--random",
    "seed": "--seed",
    "resume": "--resume",
    "scheduler": "--scheduler",
    "jobs": "--jobs",
    "batch_size": "--batch-size",
    "trajectories": "--trajectories",
    "output": "--output",
    "output_format": "--format",
    "t_end": "--t-end",
    "samples": "--samples",
    "rtol": "--rtol",
    "atol": "--atol",
    "method": "--method",
    "integrator": "--integrator",
    "evaluator": "--evaluator",
    "speed": "--speed",
    "animate": "--animate",
    "timeout": "--timeout",
}
_QUOTED_SETTING = re.compile(r"`([a-z_]+)`")


def flag_text(text: str) -> str:
    """`text` with every quoted library setting (`zipped`) replaced by its flag (--zip); other quotes kept."""
    return _QUOTED_SETTING.sub(lambda match: FLAGS.get(match.group(1), match.group(0)), text)


def for_command_line(error: E) -> E:
    """The same error (class, exit status, position) with the settings its message and hint quote named as flags."""
    message, hint = flag_text(error.message), None if error.hint is None else flag_text(error.hint)
    if message == error.message and hint == error.hint:
        return error
    # a copy made without __init__: error classes take different arguments (SystemFileError's position, ...)
    translated = type(error).__new__(type(error), message)
    translated.__dict__.update(error.__dict__)
    translated.message, translated.hint = message, hint
    return translated
