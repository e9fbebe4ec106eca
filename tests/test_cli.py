"""The command line as a whole: version, help texts, exit statuses, output hygiene, list/show/check, completion."""

from __future__ import annotations

import os
import pty
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from helpers import REPO, run_holocon
from holocon.cli import main

from holocon import __version__
from holocon.io.load import builtin_systems, load_system

BROKEN = "name: broken\ncoordinates: [x]\nkinetic: dot(x)**2/2\npotential: x +* 2\n"


def run(*args: str, env: dict[str, str] | None = None, stdin: bytes = b"") -> subprocess.CompletedProcess:
    """`python -m holocon ARGS` as a real subprocess with pipes."""
    return run_holocon(*args, env=env, stdin=stdin)


def all_commands(group: click.Group = main, prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], click.Command]]:
    """Every command and subcommand, with the words that invoke it."""
    found = []
    context = click.Context(group)
    for name in group.list_commands(context):  # click's documented look-up: the lazy group imports each command here
        command = group.get_command(context, name)
        assert command is not None, name
        found.append(((*prefix, name), command))
        if isinstance(command, click.Group):
            found.extend(all_commands(command, (*prefix, name)))
    return found


def test_python_dash_m_and_version() -> None:
    result = run("--version")
    assert result.returncode == 0
    assert result.stdout.decode().strip() == f"holocon, version {__version__}"
    assert result.stderr == b""


def test_expected_commands_exist() -> None:
    names = {words for words, _ in all_commands()}
    assert {("derive",), ("check",), ("list",), ("show",), ("cache",), ("cache", "info"), ("cache", "clear")} <= names


@pytest.mark.parametrize("words", [words for words, _ in all_commands()], ids=" ".join)
def test_every_command_has_help_text(words: tuple[str, ...]) -> None:
    result = CliRunner().invoke(main, [*words, "--help"])
    assert result.exit_code == 0
    command = dict(all_commands())[words]
    assert command.help and len(command.help.split()) >= 5, f"{' '.join(words)} needs a real help text"
    assert f"Usage: main {' '.join(words)}" in result.output or f"Usage: holocon {' '.join(words)}" in result.output
    for parameter in command.params:
        if isinstance(parameter, click.Option) and not parameter.hidden:
            assert parameter.help, f"{' '.join(words)} {parameter.opts[0]} has no help"


def test_exit_statuses_are_documented_in_help() -> None:
    for words in (["--help"], ["derive", "--help"], ["check", "--help"]):
        output = " ".join(CliRunner().invoke(main, words).output.split())
        assert "0 every file succeeded" in output and "2 the command line is wrong" in output


@pytest.mark.slow
def test_exit_statuses(tmp_path: Path) -> None:
    broken = tmp_path / "broken.yaml"
    broken.write_text(BROKEN)
    assert run("check", "disk").returncode == 0
    failed = run("check", "disk", str(broken))
    assert failed.returncode == 1
    assert failed.stdout.decode() == "disk: ok (disk-on-incline: 2 coordinates, 1 constraint)\n"
    assert failed.stderr.decode().startswith(f"{broken}:4:")
    assert run("check", "--frobnicate", "disk").returncode == 2
    assert run("check", "no/such/file.yaml").returncode == 2
    assert run("no-such-command").returncode == 2
    assert run("check").returncode == 2  # FILES is required


@pytest.mark.slow
def test_check_validates_without_deriving_and_quiet_is_silent(tmp_path: Path) -> None:
    redundant = tmp_path / "redundant.yaml"
    redundant.write_text(
        "name: twice\ncoordinates: [x, y, z]\nkinetic: (dot(x)**2 + dot(y)**2 + dot(z)**2)/2\n"
        "constraints:\n  - x - y\n  - 2*x - 2*y\n"
    )
    result = run("check", "--quiet", "disk", str(redundant))
    assert result.returncode == 1
    assert result.stdout == b""
    assert f"{redundant}:6:5: error: constraint 2 is redundant" in result.stderr.decode() and "redundant" in result.stderr.decode()
    assert run("check", "-q", "disk", "pendulum").stdout == b""


@pytest.mark.slow
def test_list_names_every_builtin_with_its_title() -> None:
    result = CliRunner().invoke(main, ["list"])
    assert result.exit_code == 0
    lines = result.output.splitlines()
    systems = builtin_systems()
    assert len(lines) == len(systems)
    for line, (name, path) in zip(lines, systems.items()):
        assert line.split(None, 1) == [name, load_system(path).title]


@pytest.mark.slow
def test_show_prints_the_file_and_the_copy_works(tmp_path: Path) -> None:
    shown = run("show", "disk")
    assert shown.returncode == 0
    assert shown.stdout == builtin_systems()["disk"].read_bytes()
    mine = tmp_path / "mine.yaml"
    mine.write_bytes(shown.stdout)
    assert run("check", str(mine)).returncode == 0
    unknown = run("show", "no-such-system")
    assert unknown.returncode == 2 and b"built-in systems: " in unknown.stderr and unknown.stdout == b""


@pytest.mark.slow
def test_no_escape_codes_in_pipes() -> None:
    for args in (["derive", "rotating-wire"], ["list"], ["check", "disk"], ["show", "disk"], ["derive", "--help"]):
        result = run(*args)
        assert result.returncode == 0, args
        assert b"\x1b" not in result.stdout + result.stderr, args


@pytest.mark.slow
def test_no_colour_on_a_terminal_with_no_color() -> None:
    master, slave = pty.openpty()
    env = {**os.environ, "NO_COLOR": "1", "TERM": "xterm"}
    process = subprocess.Popen([sys.executable, "-m", "holocon", "derive", "rotating-wire"], stdout=slave, stderr=slave, cwd=REPO, env=env)
    os.close(slave)
    output = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:
            break
        if not chunk:
            break
        output += chunk
    assert process.wait(timeout=300) == 0
    os.close(master)
    assert b"bead-on-rotating-wire" in output or b"Bead" in output
    assert b"\x1b" not in output


@pytest.mark.slow
@pytest.mark.parametrize("shell, marker", [("bash", "complete -o nosort -F"), ("zsh", "compdef"), ("fish", "complete --no-files --command holocon")])
def test_shell_completion_scripts(shell: str, marker: str) -> None:
    result = subprocess.run(["holocon"], capture_output=True, env={**os.environ, "_HOLOCON_COMPLETE": f"{shell}_source"}, timeout=300,
                            check=False)
    assert result.returncode == 0
    assert marker in result.stdout.decode()


@pytest.mark.slow
def test_completion_offers_commands_and_builtin_names() -> None:
    def complete(words: str) -> list[str]:
        env = {**os.environ, "_HOLOCON_COMPLETE": "bash_complete", "COMP_WORDS": words, "COMP_CWORD": str(len(words.split()) - (0 if words.endswith(" ") else 1))}
        result = subprocess.run(["holocon"], capture_output=True, env=env, timeout=300, check=False)
        return result.stdout.decode().splitlines()

    assert "plain,show" in complete("holocon sh")
    offered = complete("holocon derive di")
    assert "plain,disk" in offered and "file,di" in offered  # built-in names, then the shell's file completion
    assert complete("holocon show spin") == ["plain,spinning-hoop"]
