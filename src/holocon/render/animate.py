"""Animations: a system's `draw:` points placed at the solved positions, frame by frame, written as a GIF.

The frames are the solution's own samples: the caller solves at exactly the frame times (evenly spaced,
both ends included), so nothing is interpolated and every drawn point is a function of the solved
coordinates at that instant. matplotlib draws (a bare Figure, Agg) and FuncAnimation drives the frames;
the writer below hands them to Pillow.

numpy, matplotlib and Pillow are imported inside the functions that need them: the command line imports
this module to check its options before anything is solved.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from holocon.errors import SystemFileError, UsageError
from holocon.escape import matplotlib_text, one_line
from holocon.io.files import replacing
from holocon.model import Drawing, Shape, Solution, System
from holocon.render.plot import plain_text
from holocon.settings import FRAME_MS, MAX_FRAMES  # frame delay and limit: AnimateSettings' defaults

if TYPE_CHECKING:
    import numpy as np
    import sympy
    from matplotlib.figure import Figure

PIXELS = 400  # the longer side of a frame
PALETTE_SHADES = 7  # of each colour, blended with white (anti-aliased edges, transparent faces)
ANIMATE_HINT = (
    "add a 'draw:' key to the system file, for example\n"
    "  draw:\n    points: {pivot: [0, 0], bob: [x, y]}\n    shapes: [{rod: [pivot, bob]}, {mass: bob}]\n"
    "  (docs/system-format.md, section 'draw')"
)

# Later kinds are drawn on top of earlier ones.
DRAW_ORDER = ("line", "path", "curve", "trace", "string", "spring", "rectangle", "rod", "circle", "ring", "mass")
COLOURS = {
    "line": "#7f7f7f", "path": "#7f7f7f", "curve": "#7f7f7f", "trace": "#ff7f0e", "string": "#8c564b", "spring": "#2ca02c",
    "rectangle": "#9467bd", "rod": "#303030", "circle": "#1f77b4", "ring": "#1f77b4", "mass": "#d62728",
}  # fmt: skip


def _rgb(colour: str) -> tuple[int, int, int]:
    """'#rrggbb' as a triple of 0-255 integers."""
    red, green, blue = (int(colour[i : i + 2], 16) for i in (1, 3, 5))
    return red, green, blue


MASS_COLOUR = _rgb(COLOURS["mass"])  # for tests that look for masses in the pixels


@dataclass(frozen=True)
class FramePlan:
    """How a motion of length t_end becomes frames: their number, their delay, and the speed that results."""

    count: int  # frames, both ends of the motion included
    interval_ms: int
    speed: float  # seconds of motion per second of animation
    requested_speed: float

    @property
    def slowed_or_hurried(self) -> bool:
        """Whether the speed differs from the one asked for by more than 1 % (rounding or the frame limit)."""
        return abs(self.speed - self.requested_speed) > 0.01 * self.requested_speed


def plan_frames(t_end: float, speed: float = 1.0, *, interval_ms: int = FRAME_MS, max_frames: int = MAX_FRAMES) -> FramePlan:
    """Frames every interval_ms of animation, `speed` seconds of motion per second, at most max_frames of them."""
    if not (speed > 0 and math.isfinite(speed)):
        raise UsageError(f"`speed` must be a positive number, got {speed!r}")
    steps = max(1, min(max_frames - 1, round(t_end / (speed * interval_ms / 1000))))
    return FramePlan(steps + 1, interval_ms, t_end / (steps * interval_ms / 1000), speed)


def check_drawable(system: System) -> None:
    """A UsageError (exit status 2) when the system has no `draw:` key to animate."""
    if system.drawing is None:
        raise UsageError(f"`animate`: the system '{system.name}' has no 'draw:' key, so there is nothing to draw", ANIMATE_HINT)


@dataclass(frozen=True)
class Scene:
    """Every drawn quantity of a solution in numbers, one row per sample (frame)."""

    times: np.ndarray  # frames
    points: Mapping[str, np.ndarray]  # point name -> frames x 2
    radii: tuple[np.ndarray | None, ...]  # per shape of the drawing: the circle's radius per frame
    angles: tuple[np.ndarray | None, ...]  # per shape: the circle's marker angle per frame
    view: tuple[np.ndarray, np.ndarray]  # per frame: centre (frames x 2) and size (frames x 2) of the visible box
    # per shape: a rectangle's closed outline (frames x 5 x 2) or a curve's points (frames x samples x 2), else None
    outlines: tuple[np.ndarray | None, ...] = ()


def scene(system: System, solution: Solution) -> Scene:
    """The drawing evaluated at every sample of the solution (one numpy function, generated and validated as holocon.numeric.model's)."""
    import numpy as np

    drawing = _drawing(system)
    symbols = [system.time, *system.coordinates, *(parameter.symbol for parameter in system.parameters), system.mu]
    times = np.asarray(solution.times, dtype=float)
    values = [
        times, *(np.asarray(solution.samples[name], dtype=float) for name in system.coordinate_names),
        *(float(solution.parameters[parameter.name]) for parameter in system.parameters), float(solution.mu),
    ]  # fmt: skip
    # Every expression with what it is and where it stands in the file, for a message if it is not finite.
    labelled: list[tuple[sympy.Expr, str, str]] = [
        (part, f"the {axis} of point '{name}' of 'draw'", f"draw.points.{name}")
        for name, x, y in drawing.points for axis, part in (("x", x), ("y", y))
    ]  # fmt: skip
    for index, shape in enumerate(drawing.shapes):
        for what, part in _shape_parts(shape):
            if part is not None:
                labelled.append((part, f"the {what} of shape {index + 1} of 'draw'", f"draw.shapes.{index}"))
    for what, part in (("width", drawing.width), ("height", drawing.height)):
        if part is not None:
            labelled.append((part, f"the {what} of 'view'", "draw.view"))
    from holocon.numeric.model import function_from_source, generate_source

    function = function_from_source(generate_source(symbols, [part for part, _, _ in labelled]), "drawing")
    with np.errstate(all="ignore"):
        evaluated = [np.broadcast_to(np.asarray(value, dtype=float), times.shape) for value in function(*values)]
    for array, (_, what, key) in zip(evaluated, labelled):
        if not np.all(np.isfinite(array)):
            raise SystemFileError(
                f"{what} is not a finite number at t = {times[int(np.argmin(np.isfinite(array)))]:.6g}", system.position(key),
                "check its expression along the motion",
            )
        if key == "draw.view" and array[0] <= 0:
            raise SystemFileError(f"{what} is {array[0]:.6g}, not a positive length", system.position(key), "give the view's size")
    results = iter(evaluated)
    points = {name: np.column_stack([next(results), next(results)]) for name, _, _ in drawing.points}
    radii, angles, outlines = [], [], []
    for index, shape in enumerate(drawing.shapes):
        parts = {what: next(results) if part is not None else None for what, part in _shape_parts(shape)}
        radii.append(parts["radius"])
        angles.append(parts["angle"])
        if shape.kind == "rectangle":
            outlines.append(_rectangle(points[shape.points[0]], parts["width"], parts["height"], parts["angle"]))
        elif shape.kind == "curve":
            outlines.append(_curve(system, shape, index, symbols, values, parts["start of the range"], parts["end of the range"]))
        else:
            outlines.append(None)
    width = next(results) if drawing.width is not None else None
    height = next(results) if drawing.height is not None else width
    view = _view(drawing, points, radii, width, height, outlines)
    return Scene(times, points, tuple(radii), tuple(angles), view, tuple(outlines))


def _shape_parts(shape: Shape) -> tuple[tuple[str, sympy.Expr | None], ...]:
    """A shape's expressions evaluated per frame, named as in the messages (None where the shape has none)."""
    start, stop = shape.span if shape.span is not None else (None, None)
    return (
        ("radius", shape.radius), ("angle", shape.angle), ("width", shape.width), ("height", shape.height),
        ("start of the range", start), ("end of the range", stop),
    )  # fmt: skip


def _rectangle(centre: np.ndarray, width: np.ndarray, height: np.ndarray, angle: np.ndarray | None) -> np.ndarray:
    """The closed outline (frames x 5 x 2) of a rectangle of sides width x height around centre, turned by angle."""
    import numpy as np

    across = np.array([-0.5, 0.5, 0.5, -0.5, -0.5])  # the corners counter-clockwise from the lower left, and back
    up = np.array([-0.5, -0.5, 0.5, 0.5, -0.5])
    u, v = width[:, None] * across, height[:, None] * up
    turn = np.zeros_like(width) if angle is None else angle
    cos, sin = np.cos(turn)[:, None], np.sin(turn)[:, None]
    return np.stack([centre[:, :1] + u * cos - v * sin, centre[:, 1:] + u * sin + v * cos], axis=-1)


def _curve(
    system: System, shape: Shape, index: int, symbols: list, values: list, start: np.ndarray, stop: np.ndarray
) -> np.ndarray:
    """A curve's points (frames x samples x 2): its x and y at `samples` values of s evenly across the range, every frame."""
    import numpy as np

    from holocon.numeric.model import function_from_source, generate_source

    assert shape.curve is not None and shape.along is not None  # for the type checker: the loader sets them for a curve
    along = start[:, None] + (stop - start)[:, None] * np.linspace(0.0, 1.0, shape.samples)[None, :]
    function = function_from_source(generate_source([*symbols, shape.along], list(shape.curve)), "drawing")
    columns = [value[:, None] if isinstance(value, np.ndarray) else value for value in values]
    with np.errstate(all="ignore"):
        x, y = (np.broadcast_to(np.asarray(part, dtype=float), along.shape) for part in function(*columns, along))
    for axis, array in (("x", x), ("y", y)):
        if not np.all(np.isfinite(array)):
            frame, sample = np.unravel_index(int(np.argmin(np.isfinite(array))), array.shape)
            raise SystemFileError(
                f"the {axis} of shape {index + 1} of 'draw' (a curve) is not a finite number at t = {values[0][frame]:.6g},"
                f" s = {along[frame, sample]:.6g}", system.position(f"draw.shapes.{index}"), "check its expression along the motion and the range of s",
            )
    return np.stack([x, y], axis=-1)


def _drawing(system: System) -> Drawing:
    check_drawable(system)
    assert system.drawing is not None  # for the type checker: check_drawable raised otherwise
    return system.drawing


def _view(
    drawing: Drawing, points: Mapping[str, np.ndarray], radii: Sequence[np.ndarray | None], width: np.ndarray | None, height: np.ndarray | None,
    outlines: Sequence[np.ndarray | None] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """Centre and size of the visible box per frame: following a point, or one box around the whole motion."""
    import numpy as np

    if drawing.follow is not None and width is not None and height is not None:
        return points[drawing.follow], np.column_stack([width, height])
    corners = list(points.values())
    frames = len(corners[0])
    for shape, radius in zip(drawing.shapes, radii):
        if radius is not None:
            centre = points[shape.points[0]]
            corners += [centre - np.abs(radius)[:, None], centre + np.abs(radius)[:, None]]
    corners += [outline.reshape(-1, 2) for outline in outlines if outline is not None]
    stacked = np.concatenate(corners)
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    span = high - low
    biggest = float(span.max()) or 1.0
    span = np.maximum(span, 0.2 * biggest) * 1.15  # a margin, and no flat box for a motion along one line
    if width is not None:
        span[0] = float(width[0])
    if height is not None:
        span[1] = float(height[0])
    # Keep the frame between 3:4 and 4:3 by widening the narrow side.
    span = np.maximum(span, span[::-1] * 0.75)
    return np.tile((low + high) / 2, (frames, 1)), np.tile(span, (frames, 1))


class _Stage:
    """The figure and one artist per shape, moved to frame k by `show(k)`."""

    def __init__(self, system: System, scene_: Scene, pixels: int = PIXELS) -> None:
        # A bare Figure on its own Agg canvas: no pyplot, and no change to matplotlib's global backend.
        import numpy as np
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle, Polygon

        self.scene = scene_
        self.drawing = _drawing(system)
        size = scene_.view[1][0]
        aspect = float(size[0] / size[1])
        inches = (pixels / 100, pixels / 100 / aspect) if aspect >= 1 else (pixels / 100 * aspect, pixels / 100)

        class Canvas(FigureCanvasAgg):
            def draw_idle(self, *args: object, **kwargs: object) -> None:
                """Nothing: FuncAnimation asks for a whole draw after every frame, and render() draws each frame once."""

        self.figure: Figure = Figure(figsize=inches, dpi=100)
        self.canvas = Canvas(self.figure)
        # A view that holds still is drawn once, without the moving artists, and each frame only draws
        # those over a copy of it (blitting): the axes, ticks and labels were two thirds of a frame's time.
        self.still = self.drawing.follow is None
        self.background = None
        self.axes = self.figure.add_axes((0.09, 0.07, 0.88, 0.86))
        self.axes.set_aspect("equal", adjustable="box")
        # A view that follows a point shows the motion by what stays behind: beads along the lines
        # (below). A grid would do it too, but would change every pixel of every frame (four times the GIF).
        if self.drawing.follow is None:
            self.axes.grid(True, alpha=0.25)
        self.axes.tick_params(labelsize=7)
        characters = int(inches[0] * 100 / 6)  # what fits across the frame at 8 points
        # usetex off and the title escaped: a title is text, never mathtext or TeX (a matplotlibrc may ask for usetex)
        self.axes.set_title(matplotlib_text(system.title or system.name, characters), fontsize=8, usetex=False)
        if self.drawing.follow is not None:
            # Ticks and their numbers would move in every frame (and the GIF with them); the beads show the motion.
            self.axes.tick_params(left=False, bottom=False, labelbottom=False, labelleft=False)
        self.clock = self.axes.text(0.02, 0.97, "", transform=self.axes.transAxes, va="top", fontsize=8)
        self.artists: list[tuple[int, object, object | None]] = []  # shape index, artist, its companion: a spoke, beads
        for kind in DRAW_ORDER:
            for index, shape in enumerate(self.drawing.shapes):
                if shape.kind != kind:
                    continue
                colour = COLOURS[kind]
                if kind in ("circle", "ring"):
                    face = colour if kind == "circle" else "none"
                    patch = Circle((0, 0), 1, facecolor=face, edgecolor=colour, alpha=0.35 if kind == "circle" else 1.0, lw=2)
                    self.axes.add_patch(patch)
                    marker = Line2D([], [], color=colour, lw=2) if shape.angle is not None else None
                    if marker is not None:
                        self.axes.add_line(marker)
                    self.artists.append((index, patch, marker))
                    continue
                if kind == "rectangle":
                    block = Polygon(np.zeros((4, 2)), closed=True, facecolor=colour, edgecolor=colour, alpha=0.35, lw=2)
                    self.axes.add_patch(block)
                    self.artists.append((index, block, None))
                    continue
                style = {
                    "line": {"lw": 1.5}, "path": {"lw": 1.5}, "trace": {"lw": 1, "alpha": 0.6}, "string": {"lw": 1}, "spring": {"lw": 1.5},
                    "rod": {"lw": 3, "solid_capstyle": "round"}, "mass": {"ls": "none", "marker": "o", "markersize": 10},
                    "curve": {"lw": 1.5},
                }[kind]  # fmt: skip
                beads = None
                if kind == "line" and self.drawing.follow is not None:
                    beads = self.axes.add_line(Line2D([], [], color=colour, ls="none", marker="o", markersize=3))
                for _ in shape.points if kind == "trace" else (None,):
                    self.artists.append((index, self.axes.add_line(Line2D([], [], color=colour, **style)), beads))

    def moving(self) -> list:
        """The artists that change from frame to frame."""
        return [self.clock, *(artist for _, main, marker in self.artists for artist in (main, marker) if artist is not None)]

    def render(self) -> object:
        """The figure as it stands, as a Pillow RGB image (blitted over the still background when the view holds still)."""
        from PIL import Image

        if not self.still:
            self.canvas.draw()
        else:
            if self.background is None:
                # Hidden rather than marked animated: Animation.save draws animated artists too.
                for artist in self.moving():
                    artist.set_visible(False)
                self.canvas.draw()
                self.background = self.canvas.copy_from_bbox(self.figure.bbox)
                for artist in self.moving():
                    artist.set_visible(True)
            self.canvas.restore_region(self.background)
            for artist in self.moving():
                self.figure.draw_artist(artist)
        width, height = self.canvas.get_width_height()
        return Image.frombuffer("RGBA", (width, height), self.canvas.buffer_rgba(), "raw", "RGBA", 0, 1).convert("RGB")

    def show(self, k: int) -> dict[int, list]:
        """Move every artist to frame k; returns what each shape draws, as (x, y) data, by shape index."""
        import numpy as np

        points, (centres, sizes) = self.scene.points, self.scene.view
        centre, size = centres[k], sizes[k]
        self.axes.set_xlim(centre[0] - size[0] / 2, centre[0] + size[0] / 2)
        self.axes.set_ylim(centre[1] - size[1] / 2, centre[1] + size[1] / 2)
        self.clock.set_text(f"t = {self.scene.times[k]:.2f}")
        drawn: dict[int, list] = {}
        traced: dict[int, int] = {}
        for index, artist, marker in self.artists:
            shape = self.drawing.shapes[index]
            at = [points[name][k] for name in shape.points]
            outline = self.scene.outlines[index] if self.scene.outlines else None
            if shape.kind == "rectangle" and outline is not None:
                artist.set_xy(outline[k][:4])
                drawn[index] = [tuple(corner) for corner in artist.get_xy()[:4]]  # read back: what matplotlib draws
                continue
            if shape.kind == "curve" and outline is not None:
                artist.set_data(outline[k][:, 0], outline[k][:, 1])
                drawn[index] = artist.get_xydata()
                continue
            if shape.kind in ("circle", "ring"):
                radius = float(self.scene.radii[index][k])
                artist.center, artist.radius = tuple(at[0]), abs(radius)
                data = [tuple(at[0]), radius]
                if marker is not None:
                    angle = float(self.scene.angles[index][k])
                    rim = at[0] + radius * np.array([math.cos(angle), math.sin(angle)])
                    marker.set_data([at[0][0], rim[0]], [at[0][1], rim[1]])
                    data.append(tuple(rim))
                drawn[index] = data
                continue
            if shape.kind == "trace":
                which = traced.get(index, 0)
                traced[index] = which + 1
                path = points[shape.points[which]][: k + 1]
                artist.set_data(path[:, 0], path[:, 1])
                drawn.setdefault(index, []).append(path)
                continue
            if shape.kind == "line":
                if marker is not None:
                    marker.set_data(*_beads(at[0], at[1], centre, float(np.hypot(*size))).T)
                at = _across(at[0], at[1], centre, float(np.hypot(*size)))
            elif shape.kind == "spring":
                at = list(_zigzag(at[0], at[1], 0.03 * float(size.min())))
            xy = np.array(at)
            artist.set_data(xy[:, 0], xy[:, 1])
            drawn[index] = [tuple(point) for point in xy]
        return drawn


def _across(a: np.ndarray, b: np.ndarray, centre: np.ndarray, reach: float) -> list[np.ndarray]:
    """Two points of the line through a and b, either side of the point nearest to `centre`, `reach` away."""
    import numpy as np

    direction = b - a
    length = float(np.hypot(*direction))
    if length == 0:
        return [a, b]
    direction = direction / length
    foot = a + float(np.dot(centre - a, direction)) * direction
    return [foot - reach * direction, foot + reach * direction]


def _beads(a: np.ndarray, b: np.ndarray, centre: np.ndarray, reach: float) -> np.ndarray:
    """Points fixed on the line through a and b, a round distance apart, within `reach` of `centre`'s foot on it."""
    import numpy as np

    direction = b - a
    length = float(np.hypot(*direction))
    if length == 0:
        return np.array([a])
    direction = direction / length
    step = 10 ** math.floor(math.log10(reach / 8))
    step *= next(factor for factor in (1, 2, 5, 10) if step * factor >= reach / 8)
    middle = float(np.dot(centre - a, direction))
    counts = np.arange(math.ceil((middle - reach) / step), math.floor((middle + reach) / step) + 1)
    return a + np.outer(counts * step, direction)


def _zigzag(a: np.ndarray, b: np.ndarray, amplitude: float, coils: int = 8) -> list[np.ndarray]:
    """A spring from a to b: straight ends and `coils` zigzags across the line between them."""
    import numpy as np

    along = b - a
    length = float(np.hypot(*along))
    if length == 0:
        return [a, b]
    across = np.array([-along[1], along[0]]) / length * amplitude
    fractions = np.linspace(0.15, 0.85, 2 * coils + 1)
    middle = [a + f * along + (0 if i in (0, 2 * coils) else (1 if i % 2 else -1)) * across for i, f in enumerate(fractions)]
    return [a, *middle, b]


def frame_data(system: System, solution: Solution, frames: Sequence[int]) -> dict[int, dict[int, list]]:
    """What the animation draws at the given frames (shape index -> its (x, y) data), read back from the artists."""
    stage = _Stage(system, scene(system, solution))
    return {k: stage.show(k) for k in frames}


def pixel_of(system: System, solution: Solution, frame: int, xy: tuple[float, float]) -> tuple[int, int]:
    """The (column, row) pixel of the GIF frame where the drawing's point xy appears."""
    stage = _Stage(system, scene(system, solution))
    stage.show(frame)
    stage.render()
    x, y = stage.axes.transData.transform(xy)
    height = stage.figure.bbox.height
    return math.floor(x), math.floor(height - y)


@dataclass(frozen=True)
class AnimationReport:
    """What was written: the file, its frames and the speed they play at, and a note when that is not the one asked for."""

    path: Path
    frames: int
    interval_ms: int
    speed: float
    bytes: int
    note: str | None = None


def write_animation(
    system: System, solution: Solution, path: Path, *, interval_ms: int = FRAME_MS, progress: bool = False
) -> AnimationReport:
    """Draw every sample of the solution as one GIF frame, interval_ms apart, and write the file atomically."""
    from matplotlib.animation import AbstractMovieWriter, FuncAnimation

    stage = _Stage(system, scene(system, solution))

    class GifWriter(AbstractMovieWriter):
        """Frames through Pillow, palettised as they come (a third of RGB's memory), saved as GIF whatever the file's name."""

        def setup(self, fig: Figure, outfile: str | Path, dpi: float | None = None) -> None:
            super().setup(fig, outfile, dpi=dpi)
            self.frames: list = []
            self.palette = _palette()

        def grab_frame(self, **savefig_kwargs: object) -> None:
            from PIL import Image

            # One palette for every frame and no dithering: the GIF needs no local colour tables and flat
            # areas stay flat between frames, which halves its size.
            self.frames.append(stage.render().quantize(palette=self.palette, dither=Image.Dither.NONE))

        def finish(self) -> None:
            # matplotlib calls finish in a `finally`, also when a signal stopped the drawing before its first frame:
            # an IndexError here would replace the interruption (and its exit status) with an internal error
            if not self.frames:
                return
            self.frames[0].save(
                self.outfile, format="GIF", save_all=True, append_images=self.frames[1:], duration=interval_ms, loop=0
            )

    count = len(solution.times)
    animation = FuncAnimation(stage.figure, lambda k: stage.show(k) and [], frames=count, interval=interval_ms, blit=False, repeat=False)
    with plain_text(), replacing(path) as temporary, _ProgressBar(count, progress, f"animating {one_line(path.name)}") as advance:
        animation.save(temporary, writer=GifWriter(fps=1000 / interval_ms), dpi=100, progress_callback=lambda i, n: advance())
    speed = float(solution.times[-1] - solution.times[0]) / ((count - 1) * interval_ms / 1000)
    return AnimationReport(path, count, interval_ms, speed, path.stat().st_size)


def _palette() -> object:
    """A Pillow palette image: the drawing's colours, black and the grid's grey, each in shades towards white."""
    from PIL import Image

    bases = [*dict.fromkeys(COLOURS.values()), "#000000", "#b0b0b0"]
    colours = [(255, 255, 255)]
    for base in bases:
        rgb = _rgb(base)
        for shade in range(PALETTE_SHADES):
            weight = shade / PALETTE_SHADES  # 0: the colour itself
            colours.append(tuple(round(c + (255 - c) * weight) for c in rgb))
    palette = Image.new("P", (1, 1))
    palette.putpalette([value for colour in colours for value in colour] + [255, 255, 255] * (256 - len(colours)))
    return palette


class _ProgressBar:
    """A transient rich progress bar on stderr (only when asked and stderr is a terminal); yields advance()."""

    def __init__(self, total: int, enabled: bool, description: str) -> None:
        self.total, self.enabled, self.description = total, enabled and sys.stderr.isatty(), description
        self.progress = None

    def __enter__(self) -> Callable[[], None]:
        if not self.enabled:
            return lambda: None
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(
            TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
            console=Console(stderr=True), transient=True,
        )
        self.progress.start()
        task = self.progress.add_task(self.description, total=self.total)
        return lambda: self.progress.update(task, advance=1)

    def __exit__(self, *exc_info: object) -> None:
        if self.progress is not None:
            self.progress.stop()


def animate(
    system: System, solve_at: Callable[[int], Solution], path: Path, *, t_end: float, speed: float = 1.0,
    solution: Solution | None = None, progress: bool = False,
) -> AnimationReport:
    """Solve at the frame times (`solve_at(samples)`, unless `solution` already has them) and write the GIF."""
    check_drawable(system)
    plan = plan_frames(t_end, speed)
    if solution is None or len(solution.times) != plan.count:
        solution = solve_at(plan.count)
    report = write_animation(system, solution, path, interval_ms=plan.interval_ms, progress=progress)
    if not plan.slowed_or_hurried:
        return report
    why = f"at most {MAX_FRAMES} frames" if plan.count == MAX_FRAMES else f"whole frames of {plan.interval_ms} ms"
    note = f"`animate`: the animation plays at {plan.speed:.3g} times real time, not {plan.requested_speed:g} ({why} for t_end = {t_end:g})"
    return dataclasses.replace(report, note=note)
