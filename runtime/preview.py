"""Quick-look pictures of a clip: ``preview(clip, "out.png")`` draws the skeleton at a few
frames side by side; ``preview(clip, "out.gif")`` animates it.

The skeleton is drawn as lines from each joint to its parent, in a 3/4 orthographic view
(camera 35 degrees round from the +Z front, 12 degrees up, Y up), each panel following the
character, over a 50 cm ground grid. Authored key frames are drawn in orange, generated
(in-between) frames in blue, and every panel is labelled with its frame number. A root
joint with a single child (an engine ``root`` or Bandai ``joint_Root`` carrier at the
ground) is not drawn as a bone.

Needs matplotlib (not a runtime dependency: ``pip install matplotlib``); a ``.gif`` also
needs pillow (a matplotlib dependency). Output is written atomically. No torch.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.fileio import atomic_path, check_not_input
from usdinbetween.interchange.kinematics import clip_fk

EXTENSIONS = (".png", ".gif")
KEY_COLOUR = "#e66100"        # authored keys
GENERATED_COLOUR = "#1f6fb4"  # in-between frames
GROUND_COLOUR = "#c8c8c8"
STRIP_PANELS = 8              # default number of panels in a .png strip
PANELS_PER_ROW = 8
GIF_MAX_FRAMES = 300          # longer clips are drawn at a stride
GIF_MIN_DELAY_S = 0.02        # GIF players show delays under 2 cs as 10 cs: faster clips get a stride
AZIMUTH_DEG, ELEVATION_DEG = 35.0, 12.0
GRID_CM = 50.0


def _check_extension(out_path) -> str:
    ext = Path(out_path).suffix.lower()
    if ext not in EXTENSIONS:
        raise InputError(f"{out_path}: a preview is written as .png (a strip of frames) or .gif (an animation), "
                         f"not {ext or '(no extension)'!r}; choose an output name ending in .png or .gif")
    return ext


def _matplotlib():
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise InputError("preview needs matplotlib, which the runtime does not install: pip install matplotlib") from None
    return Figure, FigureCanvasAgg


def _camera(az_deg: float = AZIMUTH_DEG, el_deg: float = ELEVATION_DEG):
    """Screen right, screen up and towards-camera unit vectors of an orthographic view."""
    az, el = np.radians(az_deg), np.radians(el_deg)
    d = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    right = np.array([np.cos(az), 0.0, -np.sin(az)])
    up = np.cross(d, right)
    return right, up, d


def _pick_frames(clip: Clip, frames, ext: str) -> list[int]:
    T = clip.num_frames
    if frames is None:
        if ext == ".gif":   # at most 300 frames, each shown at least 2 cs (players slow down shorter delays)
            stride = max(1, int(np.ceil(T / GIF_MAX_FRAMES)), int(np.ceil(clip.fps * GIF_MIN_DELAY_S - 1e-9)))
            return list(range(0, T, stride))
        frames = STRIP_PANELS
    if isinstance(frames, (int, np.integer)) and not isinstance(frames, bool):
        n = int(frames)
        if n < 1:
            raise InputError(f"preview: frames must be a positive count, got {n}")
        n = min(n, T, GIF_MAX_FRAMES if ext == ".gif" else 64)
        return sorted({int(round(x)) for x in np.linspace(0, T - 1, n)})
    try:
        picked = [int(f) for f in frames]
    except (TypeError, ValueError):
        raise InputError(f"preview: frames must be a count or a list of frame numbers, got {frames!r}") from None
    bad = [f for f in picked if not 0 <= f < T]
    if bad or not picked:
        raise InputError(f"preview: frame {bad[0] if bad else '(none)'} is outside the clip's {T} frames (0-{T - 1})")
    return picked


def _bones(clip: Clip) -> list[tuple[int, int]]:
    parents = clip.skeleton.parents
    root_children = np.count_nonzero(parents == 0)
    return [(int(parents[j]), j) for j in range(1, len(parents)) if not (parents[j] == 0 and root_children == 1)]


class _Drawer:
    """Projects and draws one frame of a clip into a matplotlib Axes."""

    def __init__(self, clip: Clip, frames: list[int]):
        self.clip = clip
        _, gpos = clip_fk(clip)
        self.gpos = gpos
        self.right, self.up, self.towards = _camera()
        self.bones = _bones(clip)
        drawn = sorted({j for b in self.bones for j in b}) or list(range(len(clip.skeleton)))
        self.drawn = np.array(drawn)
        self.ground = float(gpos[..., 1][:, self.drawn].min())
        fr = np.array(frames)
        scr = self._project(gpos[fr][:, self.drawn]) - self._anchor(fr)[:, None]
        lo, hi = min(float(scr[..., 1].min()), 0.0), float(scr[..., 1].max())
        self.height = max(hi - lo, 1e-3)
        self.half_width = max(float(np.abs(scr[..., 0]).max()) * 1.15, 0.32 * self.height)
        self.y_lim = (lo - 0.06 * self.height, hi + 0.08 * self.height)

    def _project(self, p: np.ndarray) -> np.ndarray:
        return np.stack([p @ self.right, p @ self.up], axis=-1)

    def _anchor(self, frames: np.ndarray) -> np.ndarray:
        """Screen point each panel is centred on: the drawn joints' mean, dropped to the ground."""
        c = self.gpos[frames][:, self.drawn].mean(axis=1)
        c[:, 1] = self.ground
        return self._project(c)

    def draw(self, ax, f: int, label: str | None = None) -> None:
        clip = self.clip
        key = bool(clip.keys[f])
        colour = KEY_COLOUR if key else GENERATED_COLOUR
        cx, cy = self._anchor(np.array([f]))[0]
        ax.cla()
        ax.set_xlim(cx - self.half_width, cx + self.half_width)
        ax.set_ylim(cy + self.y_lim[0], cy + self.y_lim[1])
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        for s in ax.spines.values():
            s.set_visible(False)
        # Ground grid round the character.
        g = self.gpos[f, self.drawn]
        c = g.mean(axis=0)
        reach = max(self.half_width * 1.6, GRID_CM * 2)
        lo = np.floor((c[[0, 2]] - reach) / GRID_CM) * GRID_CM
        hi = np.ceil((c[[0, 2]] + reach) / GRID_CM) * GRID_CM
        for x in np.arange(lo[0], hi[0] + 1e-6, GRID_CM):
            a = self._project(np.array([[x, self.ground, lo[1]], [x, self.ground, hi[1]]]))
            ax.plot(a[:, 0], a[:, 1], color=GROUND_COLOUR, lw=0.6, zorder=0)
        for z in np.arange(lo[1], hi[1] + 1e-6, GRID_CM):
            a = self._project(np.array([[lo[0], self.ground, z], [hi[0], self.ground, z]]))
            ax.plot(a[:, 0], a[:, 1], color=GROUND_COLOUR, lw=0.6, zorder=0)
        # Bones, nearer ones on top and stronger.
        pts = self.gpos[f]
        depth = pts @ self.towards
        dmin, dmax = depth[self.drawn].min(), depth[self.drawn].max()
        span = dmax - dmin if dmax > dmin else 1.0
        scr = self._project(pts)
        for p, j in self.bones:
            d = 0.5 * (depth[p] + depth[j])
            w = (d - dmin) / span
            ax.plot(scr[[p, j], 0], scr[[p, j], 1], color=colour, lw=1.4 + 1.2 * w, alpha=0.45 + 0.55 * w,
                    solid_capstyle="round", zorder=2 + w)
        ax.scatter(scr[self.drawn, 0], scr[self.drawn, 1], s=5, color=colour, zorder=4, linewidths=0)
        text = label if label is not None else f"frame {f}" + (" (key)" if key else "")
        ax.set_title(text, fontsize=8, color=colour, pad=2)


def preview(clip: Clip, out_path, frames: int | Sequence[int] | None = None, title: str | None = None) -> list[int]:
    """Draw ``clip`` into ``out_path`` (.png: a strip of panels; .gif: an animation).

    ``frames``: None (8 evenly spaced frames for a .png, every frame for a .gif, at a
    stride past 300), a count of evenly spaced frames, or a list of frame numbers.
    Returns the frames drawn. Raises InputError for another extension, frames outside
    the clip, non-finite poses or a missing matplotlib / pillow.
    """
    out_path = Path(out_path)
    ext = _check_extension(out_path)
    if clip.num_frames == 0:
        raise InputError(f"{clip.source or 'clip'}: has no frames to preview")
    clip.check_finite()
    picked = _pick_frames(clip, frames, ext)
    Figure, FigureCanvasAgg = _matplotlib()
    drawer = _Drawer(clip, picked)
    heading = title if title is not None else (clip.name or (Path(clip.source).name if clip.source else "") or "clip")
    nkeys = int(np.count_nonzero(clip.keys))
    legend = f"{clip.num_frames} frames at {clip.fps:g} fps, {nkeys} keys"

    if ext == ".png":
        n = len(picked)
        cols = min(n, PANELS_PER_ROW)
        rows = int(np.ceil(n / cols))
        aspect = 2 * drawer.half_width / (drawer.y_lim[1] - drawer.y_lim[0])
        ph = 3.0
        pw = max(ph * aspect, 1.2)
        fig = Figure(figsize=(pw * cols, ph * rows + 0.55), dpi=100)
        FigureCanvasAgg(fig)
        for i, f in enumerate(picked):
            drawer.draw(fig.add_subplot(rows, cols, i + 1), f)
        fig.suptitle(heading, fontsize=10, y=0.995)
        fig.text(0.01, 0.005, legend, fontsize=7, color="#555555", ha="left", va="bottom")
        fig.text(0.99, 0.005, "key", fontsize=7, color=KEY_COLOUR, ha="right", va="bottom")
        fig.text(0.955, 0.005, "generated", fontsize=7, color=GENERATED_COLOUR, ha="right", va="bottom")
        fig.subplots_adjust(left=0.01, right=0.99, bottom=0.04, top=1 - 0.45 / (ph * rows + 0.55), wspace=0.02, hspace=0.15)
        with atomic_path(out_path) as tmp:
            fig.savefig(tmp, format="png")
        return picked

    try:
        from PIL import Image
    except ImportError:
        raise InputError(f"{out_path}: writing a .gif preview needs pillow (pip install pillow); "
                         "or write a .png strip instead") from None
    fig = Figure(figsize=(3.2, 4.0), dpi=80)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.06, top=0.88)
    fig.suptitle(heading, fontsize=9)
    fig.text(0.02, 0.01, legend, fontsize=6, color="#555555", ha="left", va="bottom")
    images = []
    for f in picked:
        drawer.draw(ax, f)
        canvas.draw()
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    durations = gif_durations_ms(picked, clip.fps)
    with atomic_path(out_path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0,
                       disposal=1, optimize=False)
    return picked


def gif_durations_ms(frames: Sequence[int], fps: float) -> list[int]:
    """How long each drawn frame shows in a GIF, in ms, so that the animation plays at the
    clip's real speed: GIF delays are whole centiseconds, so each frame gets the rounded
    time to the next drawn frame with the rounding error carried on (the total is the
    clip's real duration to within 10 ms; the last frame lasts one stride)."""
    f = np.asarray(list(frames), dtype=np.float64)
    stride = f[1] - f[0] if len(f) > 1 else 1.0
    ends = np.append(f[1:], f[-1] + stride) / float(fps)            # seconds at which each frame ends
    cs = np.rint(ends * 100.0) - np.rint(np.append(f[:1] / float(fps), ends[:-1]) * 100.0)
    return [int(10 * max(c, 1)) for c in cs]


def cmd_preview(args) -> int:
    """``usdinbetween preview FILE [-o OUT.png|OUT.gif] [--frames N]``: read FILE (any
    supported format) and draw it; the default output is ``<stem>.preview.png`` beside it."""
    from usdinbetween.interchange import formats
    src = Path(args.file)
    out = getattr(args, "output", None)
    out = Path(out) if out else src.with_name(f"{src.stem}.preview.png")
    _check_extension(out)
    check_not_input(out, src)
    frames = getattr(args, "frames", None)
    anim = getattr(args, "animation", None)
    clip = formats.read_clip(src, **({"animation": anim} if anim is not None else {}))
    drawn = preview(clip, out, frames=frames, title=src.name)
    nk = sum(bool(clip.keys[f]) for f in drawn)
    print(f"{src} -> {out}: {len(drawn)} frames drawn ({nk} keys, {len(drawn) - nk} generated)")
    return 0
