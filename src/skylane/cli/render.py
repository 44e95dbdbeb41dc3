"""The ``skylane render`` command: one episode as a GIF or MP4 (the drawing is skylane.env.render's)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from skylane.cli.common import (
    OverrideObservation,
    _fail,
    load_scenario,
    policy_of_checkpoint,
    scenario_for_policy,
)
from skylane.registry import POLICIES, TRANSPORTS

# matplotlib (about 1 s to import) and NumPy are imported when the command runs: `skylane --help` should not pay
# for them.

__all__ = ["render_command"]

_Policy = Enum("Policy", [(name, name) for name in POLICIES], type=str)  # skylane.registry's
_Transport = Enum("Transport", [(name, name) for name in TRANSPORTS], type=str)


def render_command(
    policy: Annotated[_Policy, typer.Option(help="a rule-based policy")] = "random",
    transport: Annotated[
        _Transport | None,
        typer.Option(help="its transport rule (default: the policy's own; vmax: the autopilot at v_max)"),
    ] = None,
    seed: Annotated[int, typer.Option(min=0, help="seed of the episode")] = 0,
    out: Annotated[Path, typer.Option(help="output file: .gif, or .mp4 (needs ffmpeg)")] = Path(
        "episode.gif"
    ),
    config: Annotated[Path | None, typer.Option(help="a skylane TOML config; default: skylane's")] = None,
    fps: Annotated[
        float, typer.Option(min=0.1, max=60.0, help="frames (slots) per second of the video")
    ] = 4.0,
    checkpoint: Annotated[
        Path | None,
        typer.Option(help="a learned agent's checkpoint (skylane.agents.load_policy); wins over --policy"),
    ] = None,
    frame: Annotated[Path | None, typer.Option(help="also write one frame as PNG here")] = None,
    frame_slot: Annotated[
        int, typer.Option(help="the slot of the --frame PNG (clipped to the episode)")
    ] = 10,
    override_observation: OverrideObservation = False,
) -> None:
    """Fly one episode and write it as a GIF (or MP4): the paper's Fig. 1 top view, one frame per slot."""
    import imageio.v3 as iio

    from skylane.baselines import make_policy
    from skylane.env.render import _ffmpeg_exe, render_episode, write_video

    cfg = load_scenario(config, {})
    if out.suffix.lower() not in (".gif", ".mp4"):
        _fail(f"--out {out}: the suffix must be .gif or .mp4")
    if out.is_dir():
        _fail(f"--out {out} is a folder: give a file name ending in .gif or .mp4")
    if frame is not None and (frame.suffix.lower() != ".png" or frame.is_dir()):
        _fail(f"--frame {frame}: give a file name ending in .png")
    if out.suffix.lower() == ".mp4" and _ffmpeg_exe() is None:
        _fail("--out .mp4 needs ffmpeg (pip install imageio-ffmpeg, or ffmpeg on PATH); use a .gif instead")
    if checkpoint is not None:
        agent = policy_of_checkpoint(checkpoint)
        if config is None:  # the scenario the agent was trained on (its observation size must match)
            cfg = getattr(agent, "config", cfg)
        elif hasattr(agent, "config"):  # the file's scenario, seen as the policy was trained to see it
            cfg = scenario_for_policy(agent, config, cfg, override_observation)
        label = f"agent {checkpoint.name}"
    else:
        name = _Policy(policy).value
        agent = make_policy(name, cfg, seed=seed, transport=transport.value if transport else None)
        label = f"policy {name}" + (f"@{transport.value}" if transport else "")
    try:
        frames, metrics = render_episode(cfg, agent, seed=seed, caption=f"skylane · {label} · seed {seed}")
    except ValueError as err:  # e.g. a checkpoint trained with another n_rf than --config's
        _fail(str(err))
    try:
        write_video(frames, out, fps)
    except OSError as err:
        _fail(f"cannot write {out}: {err}")
    typer.echo(f"{out}: {len(frames)} frames, {metrics['length']} slots")
    if frame is not None:
        from skylane.files import atomic_write

        png = iio.imwrite("<bytes>", frames[min(max(frame_slot, 0), len(frames) - 1)], extension=".png")
        try:
            atomic_write(frame, lambda tmp: Path(tmp).write_bytes(png))
        except OSError as err:
            _fail(f"cannot write {frame}: {err}")
        typer.echo(str(frame))
