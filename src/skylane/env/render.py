"""The paper's Fig. 1 as a top view of one env copy (matplotlib Agg, no GUI), and videos of whole episodes (the
``skylane render`` command, skylane.cli.render, calls :func:`render_episode` and :func:`write_video`).

The area is 2000 m x 1000 m while the highway is 20 m wide and a UAV 5 m long, so one picture cannot show both
at true scale. The frame has two panels: the whole area at equal aspect (BSs with their three sector
boresights, the highway band, serving and candidate links, the UAVs as enlarged oriented glyphs) and, below
it, a strip that follows the swarm along the highway at true longitudinal scale with the lanes (lateral scale
stretched, as noted on its axis) and each UAV's body, index and serving SIR. The y axis points down, as in
highway-env's renderer, so lane 0 (the leftmost, smallest y) is at the top.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from skylane.config import SkylaneConfig
from skylane.files import atomic_write

# matplotlib (about 1 s to import) is imported where a renderer is built, not here: importing this module (the
# PettingZoo view's render_mode, the render command) should not pay for it until a frame is drawn.

__all__ = ["AerialHighwayRenderer", "render_episode", "uav_outline", "write_video"]

BS_COLOR = "#1f4e9c"
LINK_CANDIDATE_COLOR = "#8c8c8c"
CRASH_COLOR = "#d62728"
FLASH_COLOR = "#ffb000"
UAV_COLORS = ("#e6550d", "#31a354", "#756bb1", "#d6616b", "#17becf", "#8c6d31", "#e377c2", "#636363")
SECTOR_TICK_M = 45.0  # length of a drawn sector boresight, m (a glyph, not a physical size)
AREA_GLYPH_SCALE = 7.0  # UAVs are drawn this much larger in the area panel, where 5 m is about 2 pixels
STRIP_MIN_SPAN_M = 160.0  # the strip never zooms in closer than this along the highway
STRIP_MARGIN_M = 25.0
MAX_TABLE_ROWS = 10


def uav_outline(x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float) -> np.ndarray:
    """[n, 5, 2] outlines of UAV bodies: the length x width rectangle, its front quarter drawn as a nose."""
    half_l, half_w = length / 2, width / 2
    body = np.array(
        [[-half_l, -half_w], [half_l / 2, -half_w], [half_l, 0.0], [half_l / 2, half_w], [-half_l, half_w]]
    )
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    px = x[:, None] + c * body[:, 0] - s * body[:, 1]
    py = y[:, None] + s * body[:, 0] + c * body[:, 1]
    return np.stack([px, py], axis=-1)


class AerialHighwayRenderer:
    """Draws frames of one env copy of an AerialHighwayCore; reuse it for many frames (it keeps a figure)."""

    def __init__(self, config: SkylaneConfig, dpi: int = 80, figsize: tuple[float, float] = (11.0, 6.4)):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.config = config
        self.fig = Figure(figsize=figsize, dpi=dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        self._layout_key: bytes | None = None
        # the static pixels (axes, ticks, legend, sectors), blitted under each frame
        self._background: Any = None
        self._build()
        # what changes from frame to frame is drawn over the cached background (blitting): a full matplotlib
        # draw spends most of its time laying out the static tick labels and legend text again
        self._dynamic = [
            self.bs_dots,
            self.cand_links,
            self.serve_links,
            self.strip_window,
            self.flash_uav,
            self.flash_bs,
            self.area_bodies,
            self.area_crashes,
            self.slot_text,
            self.caption,
            self.ax_strip.xaxis,
            self.strip_flash,
            self.strip_bodies,
            self.strip_crashes,
            *self.strip_labels,
            *self.table,
            self.table_more,
        ]
        for artist in self._dynamic:
            artist.set_animated(True)

    # ------------------------------------------------------------------------------------------------ figure
    def _build(self) -> None:
        from matplotlib.collections import LineCollection, PolyCollection
        from matplotlib.lines import Line2D
        from matplotlib.patches import Rectangle

        cfg, fig = self.config, self.fig
        hw, area = cfg.highway, cfg.area
        self.lane_ys = hw.lane0_y_m + hw.lane_width_m * np.arange(hw.lanes_count)
        band = (self.lane_ys[0] - hw.lane_width_m / 2, self.lane_ys[-1] + hw.lane_width_m / 2)

        ax = self.ax_area = fig.add_axes((0.055, 0.34, 0.70, 0.60), anchor="NW")
        ax.set_xlim(0, area.width_m)
        ax.set_ylim(area.height_m, 0)  # y down: lane 0 (leftmost) on top, as highway-env draws it
        ax.set_aspect("equal")
        ax.set_facecolor("#f7f7f2")
        ax.set_xlabel("x [m]", labelpad=1)
        ax.set_ylabel("y [m]", labelpad=1)
        ax.tick_params(labelsize=8)
        ax.axhspan(*band, color="#c9c9c9", zorder=1)
        ax.text(
            8,
            band[0] - 12,
            f"aerial highway: {hw.lanes_count} lanes, {hw.altitude_m:.0f} m",
            fontsize=7,
            color="#555555",
            va="bottom",
            zorder=2,
        )
        self.strip_window = Rectangle(
            (0, band[0]), 1, band[1] - band[0], fill=False, ec="#333333", lw=0.8, ls=":", zorder=2
        )
        ax.add_patch(self.strip_window)
        self.bs_dots = ax.scatter([], [], s=46, c=BS_COLOR, edgecolors="white", linewidths=0.8, zorder=6)
        self.bs_sectors = LineCollection([], colors=BS_COLOR, linewidths=1.2, zorder=5)
        ax.add_collection(self.bs_sectors)
        self.bs_labels: list[Any] = []
        self.cand_links = LineCollection(
            [], colors=LINK_CANDIDATE_COLOR, linewidths=0.6, linestyles=(0, (4, 3)), alpha=0.7, zorder=3
        )
        self.serve_links = LineCollection([], linewidths=1.8, zorder=4)
        ax.add_collection(self.cand_links)
        ax.add_collection(self.serve_links)
        self.area_bodies = PolyCollection([], edgecolors="black", linewidths=0.5, zorder=8)
        ax.add_collection(self.area_bodies)
        self.area_crashes = ax.scatter([], [], marker="x", s=60, c=CRASH_COLOR, linewidths=2.0, zorder=9)
        self.flash_uav = ax.scatter(
            [], [], marker="*", s=330, c=FLASH_COLOR, edgecolors="black", linewidths=0.6, zorder=7
        )
        self.flash_bs = ax.scatter(
            [], [], marker="o", s=420, facecolors="none", edgecolors=FLASH_COLOR, linewidths=2.4, zorder=7
        )
        self.slot_text = ax.text(
            0.01,
            0.985,
            "",
            transform=ax.transAxes,
            fontsize=12,
            fontweight="bold",
            va="top",
            zorder=10,
            bbox={"boxstyle": "round,pad=0.25", "fc": "white", "ec": "#999999", "alpha": 0.9},
        )
        self.caption = fig.text(0.055, 0.975, "", fontsize=10, va="top")

        st = self.ax_strip = fig.add_axes((0.055, 0.06, 0.925, 0.19))
        headroom = hw.lane_width_m * 1.4  # above lane 0, for the UAV labels
        st.set_ylim(band[1] + hw.lane_width_m * 0.35, band[0] - headroom)
        st.set_facecolor("#e4e4e4")
        st.tick_params(labelsize=8)
        st.set_xlabel("x [m] (true scale; lateral scale stretched)", fontsize=8, labelpad=1)
        st.set_yticks(self.lane_ys, [f"lane {k}" for k in range(hw.lanes_count)], fontsize=7)
        edges = band[0] + hw.lane_width_m * np.arange(hw.lanes_count + 1)
        for j, yb in enumerate(edges):
            outer = j in (0, hw.lanes_count)
            st.axhline(
                yb, color="white", lw=1.6 if outer else 1.0, ls="-" if outer else (0, (6, 6)), zorder=1
            )
        self.strip_bodies = PolyCollection([], edgecolors="black", linewidths=0.6, zorder=4)
        st.add_collection(self.strip_bodies)
        self.strip_crashes = st.scatter([], [], marker="x", s=70, c=CRASH_COLOR, linewidths=2.2, zorder=6)
        self.strip_flash = st.scatter(
            [], [], marker="*", s=420, c=FLASH_COLOR, edgecolors="black", linewidths=0.5, zorder=3
        )
        n_labels = cfg.uavs.n_uavs
        self.strip_labels = [
            st.text(0, 0, "", fontsize=7, ha="center", va="bottom", zorder=7, clip_on=True)
            for _ in range(n_labels)
        ]

        rows = min(n_labels, MAX_TABLE_ROWS)
        fig.text(
            0.775,
            0.93,
            f"{'UAV':>3}  {'BS':<6}{'SIR dB':>7}{'speed':>6}{'':4}{'HO':>4}",
            fontsize=8,
            family="monospace",
            va="top",
            fontweight="bold",
        )
        self.table = [
            fig.text(0.775, 0.895 - 0.033 * r, "", fontsize=8, family="monospace", va="top")
            for r in range(rows)
        ]
        self.table_more = fig.text(0.775, 0.895 - 0.033 * rows, "", fontsize=8, va="top", color="#555555")
        legend = [
            Line2D([], [], marker="o", ls="none", color=BS_COLOR, label="BS (3 sector boresights)"),
            Line2D([], [], color=UAV_COLORS[0], lw=1.8, label="serving link"),
            Line2D([], [], color=LINK_CANDIDATE_COLOR, lw=0.8, ls=(0, (4, 3)), label="candidate link"),
            Line2D(
                [],
                [],
                marker="*",
                ls="none",
                color=FLASH_COLOR,
                mec="black",
                ms=11,
                label="handover (ring: new BS)",
            ),
            Line2D([], [], marker="x", ls="none", color=CRASH_COLOR, markeredgewidth=2, label="collided"),
        ]
        fig.legend(handles=legend, loc="lower left", bbox_to_anchor=(0.768, 0.33), fontsize=8, frameon=False)

    def _draw_layout(self, bs_xy: np.ndarray) -> None:
        """BS glyphs, redrawn only when the layout changes (a reset re-draws it, docs/MODEL.md section 2)."""
        key = bs_xy.tobytes()
        if key == self._layout_key:
            return
        self._layout_key = key
        self.bs_dots.set_offsets(bs_xy)
        boresights = np.deg2rad([0.0, 120.0, 240.0])  # docs/MODEL.md section 3: 3 sectors per BS
        tips = bs_xy[:, None, :] + SECTOR_TICK_M * np.stack([np.cos(boresights), np.sin(boresights)], axis=-1)
        self.bs_sectors.set_segments([[p, t] for p, ts in zip(bs_xy, tips, strict=True) for t in ts])
        for label in self.bs_labels:
            label.remove()
        self.bs_labels = [
            self.ax_area.text(
                x + 14, y + 16, str(i), fontsize=7, color=BS_COLOR, va="top", zorder=6, animated=True
            )
            for i, (x, y) in enumerate(bs_xy)
        ]
        self._background = None

    # ------------------------------------------------------------------------------------------------- frame
    def render(
        self, core: Any, env: int = 0, handover: np.ndarray | None = None, caption: str = ""
    ) -> np.ndarray:
        """The frame of env copy ``env`` of ``core`` (an AerialHighwayCore) as an [H, W, 3] uint8 array.

        ``handover`` [U] bool marks the UAVs that handed over in the step that led here (the core's
        ``StepResult.handover``); they flash, and so does their new BS.
        """
        cfg = self.config
        U, e = core.n_uavs, env
        bs_xy = core.bs_xy[e]
        self._draw_layout(bs_xy)
        st = core.traffic
        x, y, heading = st.x[e, :U], st.y[e, :U], st.heading[e, :U]
        speed, crashed = st.speed[e, :U], st.crashed[e, :U]
        shown = st.active[e, :U] | crashed  # a collided UAV stays where it fell, marked
        flying = st.active[e, :U] & ~crashed
        serving, cand, sir = core.serving[e], core.cand[e], core.sir_db[e]
        connected = flying & (serving >= 0)
        handover = (
            np.zeros(U, dtype=bool) if handover is None else np.asarray(handover, dtype=bool) & connected
        )
        colors = np.array([UAV_COLORS[k % len(UAV_COLORS)] for k in range(U)], dtype=object)
        body_colors = np.where(crashed, "#9a9a9a", colors)

        uav_xy = np.stack([x, y], axis=-1)
        self.serve_links.set_segments([[bs_xy[serving[k]], uav_xy[k]] for k in np.flatnonzero(connected)])
        self.serve_links.set_colors(list(colors[connected]))
        self.cand_links.set_segments(
            [
                [bs_xy[i], uav_xy[k]]
                for k in np.flatnonzero(flying)
                for i in cand[k]
                if i >= 0 and i != serving[k]
            ]
        )

        length, width = cfg.uavs.length_m, cfg.uavs.width_m
        idx = np.flatnonzero(shown)
        self.area_bodies.set_verts(
            uav_outline(x[idx], y[idx], heading[idx], AREA_GLYPH_SCALE * length, AREA_GLYPH_SCALE * width)
        )
        self.area_bodies.set_facecolors(list(body_colors[idx]))
        self.area_crashes.set_offsets(uav_xy[crashed].reshape(-1, 2))
        self.flash_uav.set_offsets(uav_xy[handover].reshape(-1, 2))
        self.flash_bs.set_offsets(bs_xy[serving[handover]].reshape(-1, 2))
        self.flash_bs.set_edgecolors(list(colors[handover]) or FLASH_COLOR)

        self._draw_strip(
            x, y, heading, shown, crashed, handover, body_colors, colors, serving, sir, connected
        )
        self._draw_table(serving, sir, speed, core.book.handovers[e], connected, crashed, flying, colors)
        load = np.bincount(serving[connected], minlength=core.n_bs)
        for i, label in enumerate(self.bs_labels):
            label.set_text(f"{i} ({load[i]}/{cfg.association.quota})" if load[i] else str(i))
        slot = int(core.slot[e])
        self.slot_text.set_text(
            f"slot {slot}/{cfg.episode.duration}  ·  t = {slot / cfg.episode.policy_frequency:g} s"
        )
        self.caption.set_text(caption or f"skylane: {U} UAVs, {core.n_bs} BSs")

        if self._background is None:
            self.canvas.draw()  # animated artists are left out of it
            self._background = self.canvas.copy_from_bbox(self.fig.bbox)
        else:
            self.canvas.restore_region(self._background)
        for artist in (*self._dynamic, *self.bs_labels):
            self.fig.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def _draw_strip(
        self, x, y, heading, shown, crashed, handover, body_colors, colors, serving, sir, connected
    ):
        """The true-scale strip that follows the swarm along the highway."""
        cfg = self.config
        if shown.any():
            lo, hi = x[shown].min() - STRIP_MARGIN_M, x[shown].max() + STRIP_MARGIN_M
        else:
            lo, hi = cfg.uavs.spawn_x_m
        if hi - lo < STRIP_MIN_SPAN_M:
            mid = (lo + hi) / 2
            lo, hi = mid - STRIP_MIN_SPAN_M / 2, mid + STRIP_MIN_SPAN_M / 2
        self.ax_strip.set_xlim(lo, hi)
        self.strip_window.set_x(lo)
        self.strip_window.set_width(hi - lo)

        idx = np.flatnonzero(shown)
        self.strip_bodies.set_verts(
            uav_outline(x[idx], y[idx], heading[idx], cfg.uavs.length_m, cfg.uavs.width_m)
        )
        self.strip_bodies.set_facecolors(list(body_colors[idx]))
        xy = np.stack([x, y], axis=-1)
        self.strip_crashes.set_offsets(xy[crashed].reshape(-1, 2))
        self.strip_flash.set_offsets(xy[handover].reshape(-1, 2))  # a star behind the body
        above = cfg.highway.lane_width_m * 0.45
        for k, label in enumerate(self.strip_labels):
            label.set_visible(bool(shown[k]))
            if not shown[k]:
                continue
            label.set_position((x[k], y[k] - above))
            label.set_color("#555555" if crashed[k] else colors[k])
            label.set_text(
                f"{k}"
                + (f" {sir[k, serving[k]]:+.1f} dB" if connected[k] else (" ✕" if crashed[k] else " –"))
            )

    def _draw_table(self, serving, sir, speed, handovers, connected, crashed, flying, colors):
        """Per-UAV rows: serving BS, its SIR, the speed and the handovers so far."""
        for k, row in enumerate(self.table):
            if crashed[k]:
                text, color = f"{k:>3}  collided", "#777777"
            elif not flying[k]:
                text, color = f"{k:>3}  done", "#777777"
            else:
                bs = f"BS {serving[k]:<3}{sir[k, serving[k]]:+7.1f}" if connected[k] else f"{'no link':<13}"
                text, color = f"{k:>3}  {bs}{speed[k]:6.1f} m/s{handovers[k]:>4}", colors[k]
            row.set_text(text)
            row.set_color(color)
        hidden = len(colors) - len(self.table)
        self.table_more.set_text(f"... and {hidden} more UAVs" if hidden > 0 else "")

    def close(self) -> None:
        self.fig.clear()


# ------------------------------------------------------------------------------------------------ episodes
def render_episode(
    config: SkylaneConfig,
    policy: Any,
    seed: int = 0,
    caption: str = "",
    renderer: AerialHighwayRenderer | None = None,
) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Fly one episode of env copy 0 with ``policy`` (``act(core, obs, mask) -> (actions, autopilot)``).

    Returns the frames (the start, then one per slot, the final slot included) and the episode's docs/MODEL.md
    section 8 metrics.
    """
    from skylane.env.core import AerialHighwayCore

    core = AerialHighwayCore(config, n_envs=1, autoreset=False)  # keeps the final slot on screen
    renderer = renderer or AerialHighwayRenderer(config)
    obs, mask = core.reset(seed)
    frames = [renderer.render(core, 0, caption=caption)]
    while True:
        actions, autopilot = policy.act(core, obs, mask)
        res = core.step(actions, autopilot)
        frames.append(renderer.render(core, 0, handover=res.handover[0], caption=caption))
        obs, mask = res.obs, res.mask
        if res.episode_done[0]:
            return frames, res.episodes[0]


def write_video(frames: Sequence[np.ndarray], out: Path, fps: float) -> Path:
    """Write ``frames`` as a looping GIF (``.gif``) or an H.264 MP4 (``.mp4``, needs ffmpeg); returns out."""
    import imageio.v3 as iio

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"output {out} has suffix {out.suffix!r}: allowed .gif or .mp4")
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        # encoded in memory, then written atomically: a folder that cannot be written is one OSError here, not
        # imageio's "Exception ignored" traceback from its writer's finaliser, and never half a GIF
        data = iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
        return atomic_write(out, lambda tmp: Path(tmp).write_bytes(data))
    ffmpeg = _ffmpeg_exe()
    if ffmpeg is None:
        raise RuntimeError(
            "writing an MP4 needs ffmpeg, which was not found (neither the imageio-ffmpeg package nor an "
            "ffmpeg "
            "executable on PATH): `pip install imageio-ffmpeg`, or write a .gif"
        )
    h, w, _ = frames[0].shape
    cmd = [
        ffmpeg,
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{w}x{h}",
        "-r",
        str(fps),
        "-i",
        "-",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",  # yuv420p needs even sides
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        str(out),
    ]
    proc = subprocess.run(
        cmd,
        input=b"".join(np.ascontiguousarray(f).tobytes() for f in frames),
        capture_output=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"ffmpeg failed ({proc.returncode}): {proc.stderr.decode(errors='replace').strip()}"
        )
    return out


def _ffmpeg_exe() -> str | None:
    try:
        import imageio_ffmpeg
    except ImportError:
        return shutil.which("ffmpeg")
    return imageio_ffmpeg.get_ffmpeg_exe()
