"""Thin commands: shared options defined once, settings records, library messages free of flags, the lazy group."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from holocon.cli import main
from holocon.cli.flags import FLAGS, flag_text, for_command_line
from holocon.cli.options import integration_options

from holocon.errors import SourcePosition, SystemFileError, UsageError
from holocon.limits import LimitError
from holocon.settings import AnimateSettings, Integration, SolveSettings, SweepSettings

REPO = Path(__file__).resolve().parent.parent
SHARED = ("--t-end", "--samples", "--rtol", "--atol", "--set", "--initial")
FLAG = re.compile(r"--[a-z][a-z-]*")
# The only flags the library may name: text of the derive report (its goldens) and of exported code, both addressed
# to a reader of holocon's output, never an error of a Python call.
ALLOWED_FLAGS = {
    "symbolic/canonical.py": {"--explicit", "--unbounded", "--timeout"},  # notes in the derive report (goldens)
    "render/sections.py": {"--explicit"},  # the mass-matrix section's note (goldens)
    "render/export/plans.py": {"--lang"},  # "Exported by holocon ... (holocon export --lang c)" in the generated file
    "render/export/python.py": {"--lang"},  # the same header in the generated Python
    "render/export/c.py": {"--i"},  # C source: `--i` is a decrement, not a flag
}


def command(name: str) -> click.Command:
    """A top-level command through the group's documented look-up."""
    found = main.get_command(click.Context(main), name)
    assert found is not None
    return found


def help_records(name: str) -> dict[str, tuple[str, str]]:
    """Each option's help line (its flags with metavar, its help with the default) of command `name`."""
    cmd = command(name)
    context = click.Context(cmd, info_name=name)
    records = {}
    for parameter in cmd.params:
        if isinstance(parameter, click.Option) and (record := parameter.get_help_record(context)) is not None:
            records[max(parameter.opts, key=len)] = record
    return records


def test_solve_and_sweep_share_each_option_with_one_help_text() -> None:
    solve, sweep = help_records("solve"), help_records("sweep")
    for flag in SHARED:
        assert solve[flag] == sweep[flag], flag
    assert solve["--samples"][1].startswith("Evenly spaced samples of each solution")


def option_definitions() -> list[tuple[str, str]]:
    """(file, flag) of every click.option(...) call in cli/."""
    found = []
    for path in sorted((REPO / "cli").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "option":
                found += [(path.name, arg.value) for arg in node.args if isinstance(arg, ast.Constant) and str(arg.value).startswith("--")]
    return found


def test_each_shared_option_is_defined_once_in_the_cli() -> None:
    definitions = option_definitions()
    for flag in SHARED:
        assert [where for where, defined in definitions if defined == flag] == ["options.py"], flag


@pytest.mark.parametrize("name", ["solve", "sweep"])
def test_solve_and_sweep_take_a_handful_of_parameters(name: str) -> None:
    function = inspect.unwrap(command(name).callback)
    parameters = inspect.signature(function).parameters
    assert len(parameters) <= 8, list(parameters)  # 22 and 23 before the bundles
    assert {"values", "settings", "outputs"} <= set(parameters)


def test_a_bundle_hands_the_command_a_validated_record() -> None:
    seen = []

    @click.command()
    @integration_options
    def probe(integration: Integration) -> None:
        seen.append(integration)

    assert CliRunner().invoke(probe, ["--t-end", "2", "--samples", "5"]).exit_code == 0
    assert seen == [Integration(t_end=2.0, samples=5)]
    refused = CliRunner().invoke(probe, ["--samples", "1"])
    assert refused.exit_code == 2 and "--samples 1: at least 2 samples are needed" in refused.stderr


def string_constants(tree: ast.AST) -> list[ast.Constant]:
    """The string constants of a module (f-string parts included), docstrings left out."""
    docstrings = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)}
    return [node for node in ast.walk(tree) if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings]


def test_no_message_in_the_library_names_a_command_line_flag() -> None:
    root = REPO / "src" / "holocon"
    found = []
    for path in sorted(root.rglob("*.py")):
        allowed = ALLOWED_FLAGS.get(path.relative_to(root).as_posix(), set())
        for node in string_constants(ast.parse(path.read_text(encoding="utf-8"))):
            found += [f"{path.relative_to(root)}:{node.lineno}: {flag}" for flag in FLAG.findall(node.value) if flag not in allowed]
    assert not found, "\n".join(found)


def test_the_cli_names_its_flags_where_the_library_names_its_settings() -> None:
    assert flag_text("`zipped` and `random` exclude each other") == "--zip and --random exclude each other"
    assert flag_text("see `holocon cache info`, `unknown`") == "see `holocon cache info`, `unknown`"  # only settings change
    error = UsageError("`parameters` g: 'pendulum' has no parameter 'g'", "start elsewhere with `about` x=1")
    translated = for_command_line(error)
    assert (translated.message, translated.hint) == ("--set g: 'pendulum' has no parameter 'g'", "start elsewhere with --about x=1")
    assert type(translated) is UsageError and error.message.startswith("`parameters`")  # the library's error is left alone
    located = SystemFileError("parameter 'g' has no value", SourcePosition("open.yaml", 4, 3), "or with `parameters` g=VALUE")
    assert for_command_line(located).format() == "open.yaml:4:3: error: parameter 'g' has no value\n  hint: or with --set g=VALUE"
    assert set(FLAGS.values()) <= {option for name in ("solve", "sweep", "linearize") for option in help_records(name)} | {"--timeout"}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["sweep", "pendulum", "--zip", "--random", "3", "--mu", "0,1"], "error: --zip and --random exclude each other"),
        (["sweep", "pendulum", "--set", "G=1,2"], "--set G: 'pendulum-cartesian' has no parameter 'G'"),
        (["solve", "pendulum", "--initial", "X=1"], "--initial X: 'pendulum-cartesian' has no coordinate or velocity 'X'"),
    ],
)
def test_library_refusals_reach_the_command_line_with_flags(args: list[str], message: str) -> None:
    result = CliRunner().invoke(main, [*args, "--no-cache"])
    assert result.exit_code == 2, result.output
    assert message in result.stderr and "`" not in result.stderr.partition("hint")[0]


def test_library_errors_name_settings_not_flags() -> None:
    from holocon.analysis.sweep import make_plan
    from holocon.io.load import load_system

    with pytest.raises(UsageError) as caught:
        make_plan(load_system("pendulum"), mu="0,1", zipped=True, random=3)
    assert caught.value.message == "`zipped` and `random` exclude each other"


def test_settings_records_validate_when_made() -> None:
    assert SolveSettings().integration == Integration()
    assert SweepSettings().run == Integration() and SweepSettings().batch_size == 512
    with pytest.raises(LimitError) as caught:
        SolveSettings(samples=1)
    assert caught.value.setting == "samples"
    with pytest.raises(UsageError, match="end time must be a positive number"):
        Integration(t_end=-1.0)
    with pytest.raises(UsageError, match="`rtol` must be a positive number"):
        Integration(rtol=0.0)
    with pytest.raises(UsageError, match="`integrator` must be one of"):
        SolveSettings(integrator="Euler")
    with pytest.raises(LimitError) as caught:
        SweepSettings(batch_size=0)
    assert caught.value.setting == "batch_size"
    with pytest.raises(LimitError):
        SweepSettings(jobs=-1)
    with pytest.raises(UsageError, match="`speed` must be a positive number"):
        AnimateSettings(speed=0.0)
    assert AnimateSettings().fps == 25.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        Integration().samples = 3  # type: ignore[misc]


def test_sweep_settings_are_the_engines_record() -> None:
    from holocon.analysis import sweep

    assert sweep.Settings is Integration
    assert sweep.make_plan.__annotations__["settings"] == "Settings | None"


def test_listing_and_completing_commands_imports_none_of_them() -> None:
    code = (
        "import sys, click\n"
        "from holocon.cli import main\n"
        "names = main.list_commands(click.Context(main))\n"
        "loaded = [m for m in sys.modules if m.startswith('holocon.cli.') and m not in ('holocon.cli.app', 'holocon.cli.flags')]\n"
        "print(','.join(names), loaded, 'sympy' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[0] == "cache,check,derive,export,linearize,list,report,show,solve,sweep"
    assert done.stdout.split(" ", 1)[1].strip() == "[] False"
    assert main.get_command(click.Context(main), "no-such-command") is None
