"""The Fig. 1 top view (render_mode "rgb_array") and the ``skylane render`` command."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

import skylane
from skylane.cli.render import render_command
from skylane.config import SkylaneConfig, save_config, with_overrides
from skylane.env.core import AerialHighwayCore
from skylane.env.gym import AerialHighwayEnv, AerialHighwayVectorEnv
from skylane.env.render import AREA_GLYPH_SCALE, AerialHighwayRenderer, uav_outline, write_video

SHORT = with_overrides(SkylaneConfig(), {"episode.duration": 3})


def test_uav_outline_is_the_rotated_body_with_a_nose():
    # a 4 m x 2 m body at (10, 20), heading +90 deg: the nose (local (+2, 0)) points to +y, at (10, 22);
    # the tail's left corner (local (-2, -1)) rotates by (x, y) -> (-y, x) to (+1, -2), i.e. (11, 18)
    out = uav_outline(np.array([10.0]), np.array([20.0]), np.array([np.pi / 2]), 4.0, 2.0)
    assert out.shape == (1, 5, 2)
    np.testing.assert_allclose(out[0, 2], [10.0, 22.0], atol=1e-12)
    np.testing.assert_allclose(out[0, 0], [11.0, 18.0], atol=1e-12)


def test_render_returns_an_rgb_frame_that_changes_with_the_state():
    env = skylane.parallel_env(SHORT, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert first.shape[0] > 300 and first.shape[1] > 500
    assert first.std() > 10  # not a blank canvas
    env.step(
        {a: np.array([3, 0]) for a in env.agents}
    )  # FASTER, best candidate: the swarm moves and attaches
    second = env.render()
    assert second.shape == first.shape
    assert (second != first).any(axis=2).mean() > 0.002  # links, bodies and the slot counter were redrawn
    env.close()


def test_render_draws_bs_glyphs_where_the_bs_are():
    """A single BS at the area's centre: its blue dot lands at the matching pixel of the area panel."""
    cfg = with_overrides(
        SkylaneConfig(), {"bs.n_bs": 1, "bs.layout": "fixed", "bs.positions_m": [[1000.0, 250.0]]}
    )
    core = AerialHighwayCore(cfg, n_envs=1)
    core.reset(0)
    renderer = AerialHighwayRenderer(cfg)
    frame = renderer.render(core, 0)
    ax = renderer.ax_area
    # data -> display pixels (origin bottom left) -> array row (origin top left)
    px, py = ax.transData.transform((1000.0, 250.0))
    row, col = round(frame.shape[0] - py), round(px)
    patch = frame[row - 1 : row + 2, col - 1 : col + 2].reshape(-1, 3).astype(int)
    blue = np.array([0x1F, 0x4E, 0x9C])
    assert np.abs(patch - blue).sum(axis=1).min() < 40
    renderer.close()


def test_gym_render_and_vector_render():
    env = AerialHighwayEnv(SHORT, render_mode="rgb_array")
    env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape[2] == 3
    env.close()
    vec = AerialHighwayVectorEnv(2, config=SHORT, render_mode="rgb_array")
    vec.reset(seed=1)
    frames = vec.render()
    assert len(frames) == 2 and frames[0].shape == frame.shape
    assert not np.array_equal(frames[0], frames[1])  # two env copies, two BS layouts
    with pytest.warns(UserWarning, match="render_mode"):
        assert (
            AerialHighwayEnv(SHORT).render() is None
        )  # no render_mode: a warning and None, as Gymnasium does


def test_final_frame_shows_the_final_slot():
    env = skylane.parallel_env(SHORT, render_mode="rgb_array")
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.array([1, 0]) for a in env.agents})
    # no autoreset in the view: the core still holds the episode's last slot, which render() draws
    assert env.core.slot[0] == SHORT.episode.duration
    assert env.render().shape[2] == 3


def test_write_video_gif_roundtrip_and_errors(tmp_path):
    frames = [np.full((20, 30, 3), v, dtype=np.uint8) for v in (0, 120, 250)]
    out = write_video(frames, tmp_path / "x.gif", fps=4)
    back = iio.imread(out, index=None)
    assert back.shape[0] == 3 and back.shape[1:3] == (20, 30)
    assert abs(int(back[1, ..., :3].mean()) - 120) <= 2  # the palette keeps a flat grey
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        write_video(frames, tmp_path / "x.avi", fps=4)


def _cli() -> typer.Typer:
    """A small app with the command as skylane.cli registers it (without the learners' commands)."""
    app = typer.Typer()
    app.command("render")(render_command)
    app.callback()(lambda: None)  # keep "render" a sub-command, as in `skylane render`
    return app


def test_render_command_writes_a_readable_gif(tmp_path):
    app = _cli()
    cfg_path = save_config(SHORT, tmp_path / "short.toml")
    out, png = tmp_path / "ep.gif", tmp_path / "frame.png"
    args = ["render", "--policy", "sdb", "--seed", "3", "--config", str(cfg_path), "--out", str(out),
            "--fps", "5", "--frame", str(png), "--frame-slot", "2"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    gif = iio.imread(out, index=None)
    assert gif.shape[0] == SHORT.episode.duration + 1  # the start and one frame per slot
    assert iio.imread(png).shape[2] in (3, 4)

    bad = CliRunner().invoke(
        app, ["render", "--policy", "nope", "--out", str(out), "--config", str(cfg_path)]
    )
    assert (
        bad.exit_code == 2 and "is not one of" in bad.output and "sticky" in bad.output
    )  # typer lists the choices


def test_mp4_without_ffmpeg_is_a_clear_error(tmp_path, monkeypatch):
    from skylane.env import render

    app = _cli()
    monkeypatch.setattr(render, "_ffmpeg_exe", lambda: None)
    result = CliRunner().invoke(app, ["render", "--out", str(tmp_path / "ep.mp4")])
    assert result.exit_code == 2 and "ffmpeg" in result.output
    with pytest.raises(RuntimeError, match="ffmpeg"):
        write_video([np.zeros((4, 4, 3), np.uint8)], tmp_path / "x.mp4", fps=4)


def test_area_glyphs_are_enlarged_but_strip_bodies_true_size():
    assert AREA_GLYPH_SCALE > 1  # 5 m would be about 2 pixels in the 2000 m area panel
    cfg = SHORT
    core = AerialHighwayCore(cfg, n_envs=1)
    core.reset(0)
    renderer = AerialHighwayRenderer(cfg)
    renderer.render(core, 0)
    verts = renderer.strip_bodies.get_paths()[0].vertices
    assert np.ptp(verts[:5, 0]) == pytest.approx(cfg.uavs.length_m, rel=1e-6)  # heading 0 at spawn
    renderer.close()


def test_render_command_reports_a_bad_checkpoint(tmp_path):
    pytest.importorskip("skylane.agents")
    bad = tmp_path / "agent.pt"
    bad.write_bytes(b"not a checkpoint")
    result = CliRunner().invoke(
        _cli(), ["render", "--checkpoint", str(bad), "--out", str(tmp_path / "x.gif")]
    )
    assert result.exit_code == 2 and "agent.pt" in result.output
    assert not (tmp_path / "x.gif").exists()


def test_write_video_mp4_when_ffmpeg_is_present(tmp_path):
    from skylane.env.render import _ffmpeg_exe

    if _ffmpeg_exe() is None:
        pytest.skip("no ffmpeg (imageio-ffmpeg or on PATH)")
    # odd sides: yuv420p needs even ones, which the pad filter provides
    frames = [np.full((51, 81, 3), v, dtype=np.uint8) for v in range(0, 250, 25)]
    out = write_video(frames, tmp_path / "x.mp4", fps=4)
    assert out.stat().st_size > 0 and out.read_bytes()[4:8] == b"ftyp"  # an ISO-BMFF (MP4) container
