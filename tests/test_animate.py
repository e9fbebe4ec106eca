"""solve --animate: the frames of the GIF, and that the drawn points stand where the solution puts them."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import PENDULUM_TEXT, SYSTEMS_DIR
from helpers import run_holocon, working_directory
from holocon.cli import main
from PIL import Image

from holocon.errors import SystemFileError, UsageError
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
    with working_directory(tmp_path):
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
    with working_directory(tmp_path) as folder:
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
    with working_directory(tmp_path) as folder:
        Path("f.yaml").write_text(PENDULUM_TEXT + draw)
        result = runner.invoke(main, ["solve", "f.yaml", "--animate", "out.gif", "--no-cache", "-q"])
        assert result.exit_code == 1, result.output
        assert message in result.stderr, result.stderr
        assert sorted(path.name for path in Path(folder).iterdir()) == ["f.yaml"]


@pytest.mark.slow
def test_several_files_get_one_gif_each(tmp_path: Path) -> None:
    runner = CliRunner()
    with working_directory(tmp_path) as folder:
        result = runner.invoke(main, ["solve", "pendulum", "disk", "--animate", "out.gif", "--t-end", "0.2", "--no-cache", "-q", "-f", "csv"])
        assert result.exit_code == 0, result.output
        written = sorted(path.name for path in Path(folder).iterdir())
        assert written == ["out-disk-on-incline.gif", "out-pendulum-cartesian.gif"]
        assert [Image.open(name).n_frames for name in written] == [6, 6]


# --- rectangles and curves ---------------------------------------------------------------------------

SHAPES = (
    "draw:\n  points: {pivot: [0, 0], bob: [x, y]}\n  shapes:\n    - rod: [pivot, bob]\n"
    "    - {rectangle: bob, width: 0.4, height: 0.2, angle: \"atan2(y, x)\"}\n"
    "    - {curve: [\"cos(s)*cos(t) - sin(s)*sin(t)/2\", \"cos(s)*sin(t) + sin(s)*cos(t)/2\"], s: [0, 2*pi], samples: 40}\n"
)


def _hand_solution(system: System, times: np.ndarray, x: np.ndarray, y: np.ndarray) -> Solution:
    """A Solution made of given samples: the drawing is a function of them, whatever solved them."""
    return Solution(system, 0.0, {p.name: p.value for p in system.parameters}, {}, tuple(times), {"x": tuple(x), "y": tuple(y)}, None, {})


def test_rectangles_and_curves_are_drawn_where_their_formulas_put_them() -> None:
    """Read back from the matplotlib artists: the turned rectangle's corners and the turning ellipse's points."""
    system = load_system_text(PENDULUM_TEXT + SHAPES, "f.yaml")
    times = np.linspace(0, 1.2, 13)
    theta = 0.3 + 0.5 * np.sin(3 * times)  # any motion of the bob on its circle
    x, y = np.sin(theta), -np.cos(theta)
    frames = [0, 5, 12]
    drawn = frame_data(system, _hand_solution(system, times, x, y), frames)
    (rectangle,), (curve,) = shapes_of(system, "rectangle"), shapes_of(system, "curve")
    for k in frames:
        turn = np.arctan2(y[k], x[k])
        along, across = np.array([np.cos(turn), np.sin(turn)]), np.array([-np.sin(turn), np.cos(turn)])
        corners = [np.array([x[k], y[k]]) + a * 0.2 * along + b * 0.1 * across for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        np.testing.assert_allclose(drawn[k][rectangle], corners, rtol=0, atol=1e-12)
        s = np.linspace(0, 2 * np.pi, 40)
        t = times[k]
        ellipse = np.column_stack([np.cos(s) * np.cos(t) - np.sin(s) * np.sin(t) / 2, np.cos(s) * np.sin(t) + np.sin(s) * np.cos(t) / 2])
        np.testing.assert_allclose(drawn[k][curve], ellipse, rtol=0, atol=1e-12)
    # The view holds the whole drawing, the ellipse (1 from its centre along its long axis) included.
    centre, size = scene(system, _hand_solution(system, times, x, y)).view
    assert np.all(centre[0] - size[0] / 2 <= -1) and np.all(centre[0] + size[0] / 2 >= 1)


def test_a_curve_range_may_move_and_a_rectangle_defaults_to_no_turn() -> None:
    draw = (
        "draw:\n  points: {bob: [x, y]}\n  shapes:\n    - {rectangle: bob, width: 2, height: 1}\n"
        "    - {curve: [s, x*s], s: [0, 1 + t]}\n"
    )
    system = load_system_text(PENDULUM_TEXT + draw, "f.yaml")
    times = np.array([0.0, 1.0])
    drawn = frame_data(system, _hand_solution(system, times, np.array([0.6, 0.8]), np.array([-0.8, -0.6])), [1])[1]
    np.testing.assert_allclose(drawn[0], [(-0.2, -1.1), (1.8, -1.1), (1.8, -0.1), (-0.2, -0.1)], atol=1e-12)
    assert len(drawn[1]) == 100  # the default samples
    np.testing.assert_allclose(drawn[1][-1], (2.0, 1.6), atol=1e-12)  # s runs to 1 + t = 2; y = x*s


@pytest.mark.parametrize(
    ("shape", "token", "message", "hint"),
    [
        ("{rectangle: bob, width: 1}", "rectangle", "a rectangle of 'draw' needs a 'height'", "for example '- {rectangle: block, width: 2*a, height: a, angle: theta}'"),
        ("{rectangle: bob, width: 1, height: 1, radius: 2}", "radius", "unknown key 'radius' in a rectangle of 'draw'", "a rectangle has 'width', 'height' and 'angle'"),
        ("{rectangle: bob, widht: 1, height: 1}", "widht", "unknown key 'widht' in a rectangle of 'draw'", "did you mean 'width'?"),
        ("{rectangle: [bob, pivot], width: 1, height: 1}", "[bob", "a rectangle of 'draw' names 2 points: a rectangle (a block) is drawn around 1 centre point", None),
        ("{rectangle: bob, width: dot(x), height: 1}", "dot(x)", "the width of a rectangle contains a velocity", None),
        ("{rectangle: bob, width: 1, height: 1, angle: u}", "u}", "in the angle of a rectangle: unknown name 'u'", None),
        ("{curve: [s, s**2]}", "curve", "a curve of 'draw' needs 's', the range of its parameter", "for example '- {curve: [a*cos(s), b*sin(s)], s: [0, 2*pi]}'"),
        ("{curve: [s, s**2, 1], s: [0, 1]}", "[s, s**2, 1]", "a curve of 'draw' must be [x, y] (2 expressions of s), not a list of 3", None),
        ("{curve: bob, s: [0, 1]}", "bob", "a curve of 'draw' must be [x, y] (2 expressions of s), not a single value", None),
        ("{curve: [s, s**2], s: 1}", "1}", "the range 's' of a curve must be [from, to] (2 expressions), not a single value", None),
        ("{curve: [s, u], s: [0, 1]}", "u]", "in the y of a curve: unknown name 'u'", None),
        ("{curve: [s, s], s: [0, s]}", "s]}", "in the end of the range of a curve: unknown name 's'", None),
        ("{curve: [s, s], s: [0, 1], samples: 1}", "1}", "the samples of a curve must be a whole number from 2 to 1000, not '1'", "the points drawn along the curve (default 100)"),
        ("{curve: [s, s], s: [0, 1], samples: 2.5}", "2.5", "the samples of a curve must be a whole number from 2 to 1000, not '2.5'", None),
        ("{curve: [s, s], s: [0, 1], radius: 1}", "radius", "unknown key 'radius' in a curve of 'draw'", "a curve has 's' and 'samples'"),
        ("{curve: [s, dot(y)], s: [0, 1]}", "dot(y)", "the y of a curve contains a velocity", None),
    ],
)
def test_rectangle_and_curve_errors_point_at_the_token(shape: str, token: str, message: str, hint: str | None) -> None:
    """Each message with its exact wording, at the line and column of the token it is about."""
    line = f"    - {shape}"
    draw = f"draw:\n  points: {{pivot: [0, 0], bob: [x, y]}}\n  shapes:\n    - rod: [pivot, bob]\n{line}\n"
    with pytest.raises(SystemFileError) as caught:
        load_system_text(PENDULUM_TEXT + draw, "f.yaml")
    error = caught.value
    assert f"{error.position}: error: {error.message}" == f"f.yaml:14:{line.rindex(token) + 1}: error: {message}"
    if hint is not None:
        assert error.hint == hint


def test_a_curve_in_a_system_with_its_own_s_is_refused() -> None:
    text = PENDULUM_TEXT.replace("  g: 9.81\n", "  g: 9.81\n  s: 2\n")
    draw = "draw:\n  points: {bob: [x, y]}\n  shapes:\n    - {curve: [s, s], s: [0, 1]}\n"
    with pytest.raises(SystemFileError) as caught:
        load_system_text(text + draw, "f.yaml")
    error = caught.value
    column = "    - {curve: [s, s], s: [0, 1]}".index(" s:") + 2  # at the key 's'
    assert (str(error.position), error.message) == (f"f.yaml:14:{column}", "a curve's parameter is 's', which is also a parameter of the system")
    assert error.hint == "rename the system's 's': in a curve's expressions 's' is the curve's parameter"


def test_rectangles_and_curves_round_trip_through_to_yaml() -> None:
    system = load_system_text(PENDULUM_TEXT + SHAPES, "f.yaml")
    again = load_system_text(system.to_yaml(), "copy.yaml")
    assert again.drawing == system.drawing


@pytest.mark.slow
def test_the_gif_shows_the_block_where_the_solution_puts_it(tmp_path: Path) -> None:
    """caldirola-kanai draws its mass as a rectangle: its colour at the solved x in frames of the GIF."""
    result = holocon("solve", "caldirola-kanai", "--t-end", "2", "--samples", "51", "--animate", "out.gif", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    system = load_system(SYSTEMS_DIR / "caldirola-kanai.yaml")
    solution = solve(system, t_end=2, samples=51)
    gif = Image.open(tmp_path / "out.gif")
    purple = np.array([0x94, 0x67, 0xBD])
    for k in (0, 25, 50):
        gif.seek(k)
        frame = np.asarray(gif.convert("RGB"), dtype=float)
        column, row = pixel_of(system, solution, k, (solution.samples["x"][k], 0.1))  # inside the block, off the spring
        blended = 255 - 0.35 * (255 - purple)  # the face is drawn at alpha 0.35 over white
        assert np.abs(frame[row, column] - blended).max() < 40, (k, frame[row, column])


def test_the_documented_rectangle_and_curve_example_draws() -> None:
    """docs/system-format.md's block and turning ellipse, under a system with x, a, b and w: loaded and evaluated."""
    page = (SYSTEMS_DIR.parent / "docs" / "system-format.md").read_text(encoding="utf-8")
    example = next(block for block in page.split("```yaml\n")[1:] if "rectangle: block" in block).split("```")[0]
    base = "name: block\ncoordinates: [x]\nparameters: {a: 1.0, b: 0.5, w: 2.0}\nkinetic: dot(x)**2/2\npotential: x**2/2\n"
    system = load_system_text(base + example, "f.yaml")
    times = np.linspace(0, 1, 3)
    solution = Solution(system, 0.0, {p.name: p.value for p in system.parameters}, {}, tuple(times), {"x": (0.1, 0.2, 0.3)}, None, {})
    drawn = frame_data(system, solution, [2])[2]
    (rectangle,), (curve,) = shapes_of(system, "rectangle"), shapes_of(system, "curve")
    np.testing.assert_allclose(drawn[rectangle][0], (0.3 - 0.2, -0.15), atol=1e-12)
    np.testing.assert_allclose(drawn[curve][0], (np.cos(2.0), np.sin(2.0)), atol=1e-12)  # s = 0: a*(cos(w t), sin(w t))
