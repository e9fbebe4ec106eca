"""Run the example notebooks on a real Jupyter kernel and write them back with their outputs.

    python docs/examples/execute.py                 # every docs/examples/*.ipynb, in place
    python docs/examples/execute.py disk.ipynb      # one of them

The kernel is this Python (sys.executable) through ipykernel, declared in a temporary kernel spec, so
nothing is installed into the user's Jupyter directories and the notebook runs against the holocon
that runs this script. tests/test_notebook.py executes the notebooks the same way.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

KERNEL_NAME = "holocon-python"
HERE = Path(__file__).resolve().parent


@contextlib.contextmanager
def kernel_environment() -> Iterator[str]:
    """A temporary kernel spec for this interpreter, and Jupyter/IPython state kept in a temporary directory."""
    saved = dict(os.environ)
    with tempfile.TemporaryDirectory(prefix="holocon-kernel-") as directory:
        spec = Path(directory, "kernels", KERNEL_NAME)
        spec.mkdir(parents=True)
        (spec / "kernel.json").write_text(json.dumps({
            "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
            "display_name": "Python (holocon)",
            "language": "python",
        }))
        os.environ["JUPYTER_PATH"] = os.pathsep.join(filter(None, [directory, saved.get("JUPYTER_PATH")]))
        os.environ["JUPYTER_RUNTIME_DIR"] = str(Path(directory, "runtime"))
        os.environ["IPYTHONDIR"] = str(Path(directory, "ipython"))
        os.environ.pop("MPLBACKEND", None)  # CI's Agg would keep the kernel from showing figures inline
        try:
            yield KERNEL_NAME
        finally:
            os.environ.clear()
            os.environ.update(saved)


def execute(path: Path, timeout: float = 120):
    """The notebook at `path`, executed top to bottom in its own directory (an nbformat NotebookNode)."""
    import nbformat
    from nbclient import NotebookClient

    notebook = nbformat.read(path, as_version=4)
    for cell in notebook.cells:
        cell.metadata.pop("execution", None)  # timestamps of an earlier run
    with kernel_environment() as kernel_name:
        client = NotebookClient(
            notebook, timeout=timeout, kernel_name=kernel_name, record_timing=False,  # no timestamps: re-runs diff cleanly
            resources={"metadata": {"path": str(path.parent)}},
        )
        client.execute()
    notebook.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return notebook


def main(arguments: list[str]) -> None:
    import nbformat

    paths = [HERE / name for name in arguments] or sorted(HERE.glob("*.ipynb"))
    for path in paths:
        notebook = execute(path)
        temporary = path.with_suffix(".ipynb.tmp")
        nbformat.write(notebook, temporary)
        temporary.replace(path)  # atomic: a failed run leaves the committed notebook as it was
        print(f"{path.name}: executed, outputs written")


if __name__ == "__main__":
    main(sys.argv[1:])
