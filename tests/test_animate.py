"""solve --animate: the frames of the GIF, and that the drawn points stand where the solution puts them."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import PENDULUM_TEXT, SYSTEMS_DIR
from helpers import run_holocon
from holocon.cli import main
from PIL import Image

from holocon.errors import UsageError
from holocon.io.load import load_system, load_system_text
from holocon.model import Solution, System
from holocon.numeric.integrate import solve
from holocon.render import text
from holocon.render.animate import FRAME_MS, MASS_COLOUR, MAX_FRAMES, frame_data, pixel_of, plan_frames, scene
from holocon.symbolic.derive import derive

DRAWN = (
    "atwood", "caldirola-kanai", "circling-pivot", "cone", "cylinders", "disk", "double-atwood", "double-pendulum", "drag-pendulum",
    "helix", "hoop", "pendulum", "rotating-parabola", "rotating-wire", "shaken-pendulum", "sphere", "spherical", "spinning-hoop",
    "spring-incline", "triangle", "varying-length", "yoyo",
)  # fmt: skip
DRAW = "draw:\n  points: {pivot: [0, 0], bob: [x, y]}\n  shapes:\n    - rod: [pivot, bob]\n    - mass: bob\n"


def shapes_of(system: System, kind: str) -> list[int]:
    return [index for index, shape in enumerate(system.drawing.shapes) if shape.kind == kind]


def test_frames_are_every_40_ms_in_real_time_and_bounded() -> None:
    assert FRAME_MS == 40  # GIF delays are hundredths of a second: 40 ms is exact, 1000/30 is not
    assert (plan_frames(10).count, plan_frames(10).speed, plan_frames(10).slowed_or_hurried) == (251, 1.0, False)
    assert (plan_frames(10, 2).count, plan_frames(4, 0.5).count, plan_frames(10, 0.5).count) == (126, 201, MAX_FRAMES)
    long = plan_frames(100)
    assert long.count == MAX_FRAMES and long.speed == pytest.approx(100 / ((MAX_FRAMES - 1) * 0.04)) and long.slowed_or_hurried
    short = plan_frames(0.05)
    assert short.count == 2 and short.speed == pytest.approx(1.25)
    with pytest.raises(UsageError):
        plan_frames(1, 0)


@pytest.mark.slow
def test_drawn_points_are_the_solution_positions() -> None:
    """Read back from the artists of frames 0, 12, 25: rods, masses and the trace at the solved (x1, y1), (x2, y2)."""
    system = load_system(SYSTEMS_DIR / "double-pendulum.yaml")
    solution = solve(system, t_end=1, samples=26)
    frames = [0, 12, 25]
    drawn = frame_data(system, solution, frames)
    (upper, lower), (masses,), (trace,) = shapes_of(system, "rod"), shapes_of(system, "mass"), shapes_of(system, "trace")
    for k in frames:
        bob1 = (solution.samples["x1"][k], solution.samples["y1"][k])
        bob2 = (solution.samples["x2"][k], solution.samples["y2"][k])
        np.testing.assert_allclose(drawn[k][upper], [(0, 0), bob1], rtol=0, atol=1e-14)
        np.testing.assert_allclose(drawn[k][lower], [bob1, bob2], rtol=0, atol=1e-14)
        np.testing.assert_allclose(drawn[k][masses], [bob1, bob2], rtol=0, atol=1e-14)
        path = np.column_stack([solution.samples["x2"][: k + 1], solution.samples["y2"][: k + 1]])
        np.testing.assert_allclose(drawn[k][trace][0], path, rtol=0, atol=1e-14)
        # The drawing is of the constrained system: rods of the file's lengths l1 = l2 = 1.
        assert np.hypot(*bob1) == pytest.approx(1, abs=1e-9)
        assert np.hypot(bob2[0] - bob1[0], bob2[1] - bob1[1]) == pytest.approx(1, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "rolling_radius"), [("disk", "R"), ("hoop", "R"), ("sphere", "R"), ("yoyo", "r")])
def test_rolling_bodies_are_drawn_rolling_without_slipping(name: str, rolling_radius: str) -> None:
    """The marker turns clockwise by (distance travelled)/(rolling radius), at the rolling radius from the line it rolls on."""
    system = load_system(SYSTEMS_DIR / f"{name}.yaml")
    solution = solve(system, t_end=1, samples=21)
    frames = list(range(21))
    drawn = frame_data(system, solution, frames)
    body = next(index for index in shapes_of(system, "circle") + shapes_of(system, "ring") if system.drawing.shapes[index].angle is not None)
    centres = np.array([drawn[k][body][0] for k in frames])
    rims = np.array([drawn[k][body][2] for k in frames])
    marker = np.arctan2(rims[:, 1] - centres[:, 1], rims[:, 0] - centres[:, 0])
    travelled = np.hypot(*(centres - centres[0]).T)
    assert travelled[-1] > 0.4  # it did move (the yo-yo least: 0.44 in 1 s)
    expected = marker[0] - travelled / solution.parameters[rolling_radius]
    # Compared on the circle: the yo-yo turns by more than pi between frames, so the angles cannot be unwrapped.
    np.testing.assert_allclose(np.angle(np.exp(1j * (marker - expected))), 0, rtol=0, atol=1e-9)
    lines = shapes_of(system, "line")
    for k in frames if lines else ():
        (a, b), radius = np.array(drawn[k][lines[0]]), solution.parameters[rolling_radius]
        (ux, uy), (vx, vy) = b - a, centres[k] - a
        distance = abs(ux * vy - uy * vx) / np.hypot(ux, uy)
        assert distance == pytest.approx(radius, rel=1e-12)


@pytest.mark.parametrize("name", DRAWN)
def test_shipped_drawings_evaluate_and_leave_the_system_unchanged(name: str) -> None:
    """Every shipped drawing gives finite points and a positive view; without its draw: block the System is the same."""
    path = SYSTEMS_DIR / f"{name}.yaml"
    system = load_system(path)
    assert system.drawing is not None
    rng = np.random.default_rng(7)
    times = tuple(np.linspace(0, 1, 5))
    solution = Solution(
        system, 0.1, {p.name: p.value for p in system.parameters}, {}, times,
        {q: tuple(rng.uniform(0.1, 1.0, 5)) for q in system.coordinate_names}, None, {},
    )  # fmt: skip
    drawn = scene(system, solution)
    assert all(np.all(np.isfinite(xy)) for xy in drawn.points.values())
    assert np.all(drawn.view[1] > 0)
    plain = path.read_text().split("\ndraw:")[0] + "\n"
    without = load_system_text(plain, str(path))

    def core(s: System) -> System:
        kept = {key: value for key, value in s.positions.items() if not key.startswith("draw")}
        return dataclasses.replace(s, text="", drawing=None, positions=kept)

    assert without.drawing is None and core(without) == core(system)


def test_a_drawing_does_not_change_the_derivation() -> None:
    system = load_system_text(PENDULUM_TEXT + DRAW, "f.yaml")
    plain = load_system_text(PENDULUM_TEXT, "f.yaml")
    assert text.render_derivation(derive(system), styled=False) == text.render_derivation(derive(plain), styled=False)


def holocon(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return run_holocon(*args, cwd=cwd, cache=cwd / "cache", text=True)


@pytest.mark.slow
def test_the_gif_has_a_frame_per_40_ms_with_the_bob_where_the_solution_puts_it(tmp_path: Path) -> None:
    """End to end in a real process: frame count and delay from Pillow, and the bob's pixels in every 5th frame."""
    result = holocon("solve", "pendulum", "--animate", "swing.gif", "--t-end", "1", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "pendulum-cartesian" in result.stdout  # the table is still printed
    assert sorted(path.name for path in tmp_path.iterdir()) == ["cache", "swing.gif"]  # no temporary file left
    gif = Image.open(tmp_path / "swing.gif")
    assert (gif.n_frames, gif.info["duration"]) == (26, FRAME_MS)
    system = load_system("pendulum")
    solution = solve(system, t_end=1, samples=26)  # the frame times, solved again here
    for k in range(0, 26, 5):
        gif.seek(k)
        frame = gif.convert("RGB")
        x, y = solution.samples["x"][k], solution.samples["y"][k]
        assert _close(frame.getpixel(pixel_of(system, solution, k, (x, y))), MASS_COLOUR), k
        if abs(x) > 0.15:  # where the bob would be if it swung the other way: no mass there
            assert not _close(frame.getpixel(pixel_of(system, solution, k, (-x, y))), MASS_COLOUR), k


def _close(pixel: tuple[int, ...], colour: tuple[int, int, int]) -> bool:
    return max(abs(a - b) for a, b in zip(pixel, colour)) <= 24


@pytest.mark.slow
def test_speed_sets_the_frames_and_a_rounded_speed_is_noted(tmp_path: Path) -> None:
    runner = CliRunner()
    with runner.isolated_filesystem(temp_dir=tmp_path):
        result = runner.invoke(main, ["solve", "pendulum", "--animate", "fast.gif", "--t-end", "2", "--speed", "4", "--no-cache"])
        assert result.exit_code == 0, result.output
        assert Image.open("fast.gif").n_frames == 13  # 2 s at 4x: 12.5 intervals of 40 ms, rounded to 12
        assert "plays at 4.17 times real time, not 4" in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["f.yaml", "--animate", "out.gif"], "the system 'bob' has no 'draw:' key"),
        (["pendulum", "--speed", "2"], "--speed goes with --animate"),
        (["pendulum", "--animate", "out.gif", "--mu", "0", "--mu", "1"], "several --mu values"),
        (["pendulum", "--animate", "no/such/folder/out.gif"], "does not exist"),
        (["pendulum", "--animate", "out.gif", "--speed", "0"], "--speed"),
    ],
)
def test_animate_usage_errors_exit_2_and_write_nothing(tmp_path: Path, args: list[str], message: str) -> None:
    runner = CliRunner()
    with runner.isolated_filesystem(temp_dir=tmp_path) as folder:
        Path("f.yaml").write_text(PENDULUM_TEXT)
        result = runner.invoke(main, ["solve", *args, "--no-cache"])
        assert result.exit_code == 2, result.output
        assert message in result.stderr and "Traceback" not in result.stderr
        assert sorted(path.name for path in Path(folder).iterdir()) == ["f.yaml"]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("draw", "message"),
    [
        (DRAW.replace("bob: [x, y]", "bob: [log(x - 5), y]"), "f.yaml:11:27: error: the x of point 'bob' of 'draw' is not a finite number at t = 0"),
        (DRAW + "    - {circle: bob, radius: sqrt(x - 5)}\n", "f.yaml:15:7: error: the radius of shape 3 of 'draw' is not a finite number at t = 0"),
    ],
)
def test_what_is_not_finite_fails_at_its_position_and_writes_nothing(tmp_path: Path, draw: str, message: str) -> None:
    runner = CliRunner()
    with runner.isolated_filesystem(temp_dir=tmp_path) as folder:
        Path("f.yaml").write_text(PENDULUM_TEXT + draw)
        result = runner.invoke(main, ["solve", "f.yaml", "--animate", "out.gif", "--no-cache", "-q"])
        assert result.exit_code == 1, result.output
        assert message in result.stderr, result.stderr
        assert sorted(path.name for path in Path(folder).iterdir()) == ["f.yaml"]


@pytest.mark.slow
def test_several_files_get_one_gif_each(tmp_path: Path) -> None:
    runner = CliRunner()
    with runner.isolated_filesystem(temp_dir=tmp_path) as folder:
        result = runner.invoke(main, ["solve", "pendulum", "disk", "--animate", "out.gif", "--t-end", "0.2", "--no-cache", "-q", "-f", "csv"])
        assert result.exit_code == 0, result.output
        written = sorted(path.name for path in Path(folder).iterdir())
        assert written == ["out-disk-on-incline.gif", "out-pendulum-cartesian.gif"]
        assert [Image.open(name).n_frames for name in written] == [6, 6]
