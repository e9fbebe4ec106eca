"""The code-cache policy of a solve: a system's numeric model from cached generated code, without sympy when it can.

An unchanged file's generated source (holocon.numeric.model's NumericCode) is read back from holocon.io.cache
and executed once its validator accepts it; only a miss loads the file, derives it (through the derivation
cache) and generates the code again. `holocon solve` and `holocon.solve` both go through here, so that a
repeated solve of the same file imports numpy and scipy alone. Nothing here imports sympy at module level.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from holocon.budget import stage

if TYPE_CHECKING:
    from holocon.model import System
    from holocon.numeric.model import NumericModel

NUMERIC_CODE = "numeric-code"  # the kind of cached_text entry that holds a system's generated source
MAX_CACHED_FILE_BYTES = 256 * 1024  # holocon.io.load's limit: a larger file is never in the cache
BUILTIN_PACKAGE = "holocon.systems"  # holocon.io.load.BUILTIN_PACKAGE, named here to keep load (and sympy) out


def system_path(name: str | Path) -> Path | None:
    """The file `name` names (a path, else a built-in system's), or None; holocon.io.load.resolve_system_path without sympy."""
    candidate = Path(name)
    if candidate.exists():
        return candidate if candidate.is_file() else None
    text = str(name)
    if not text or "/" in text or "\\" in text or text.startswith("."):
        return None
    from importlib import resources

    builtin = resources.files(BUILTIN_PACKAGE) / f"{text}.yaml"
    return Path(str(builtin)) if builtin.is_file() else None


def numeric_model(system: System, use_cache: bool) -> NumericModel:
    """The numpy functions of a system, from the code cache, else generated from its (cached) mass-matrix-form derivation."""
    from holocon.io.cache import cached_derive, cached_text
    from holocon.numeric.model import NumericCode, generate_code, model_from_code

    def generate() -> str:
        with stage("deriving"):
            derivation = cached_derive(system, use_cache=use_cache, explicit=False)
        with stage("generating the numeric functions"):
            return generate_code(system, derivation).to_json()

    text = cached_text(NUMERIC_CODE, system.text, system.source, {}, generate, use_cache=use_cache, check=NumericCode.checked)
    return model_from_code(NumericCode.from_json(text), system)


def cached_model(name: str | Path) -> NumericModel | None:
    """The numeric model of a file or built-in name from the code cache alone (numpy only), or None on a miss."""
    from holocon.io.cache import cached_text
    from holocon.numeric.model import NumericCode, UnsafeSource, model_from_code

    path = system_path(name)
    if path is None:
        return None
    name = str(name)
    with stage("loading"):
        try:
            with open(path, "rb") as stream:
                data = stream.read(MAX_CACHED_FILE_BYTES + 1)
            text = data.decode("utf-8")
        except (OSError, UnicodeDecodeError):
            return None
        if len(data) > MAX_CACHED_FILE_BYTES:
            return None
        stored = cached_text(NUMERIC_CODE, text, name, {}, None, check=NumericCode.checked)
        if stored is None:
            return None
        try:
            code = NumericCode.from_json(stored)
            if code.info.text != text:
                return None
            return model_from_code(code.read_as(name))
        except (UnsafeSource, ValueError, KeyError, TypeError):
            return None
