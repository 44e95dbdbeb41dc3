"""Parity of skylane's traffic engine with highway-env 1.12: committed fixtures, and live when installed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skylane.traffic import reference_rollout, reference_trace

FIXTURES = Path(__file__).parent / "fixtures" / "highway_env"
NAMES = sorted(p.stem for p in FIXTURES.glob("*.npz"))
POSITION_SPEED_TOL = 1e-6
HEADING_TOL = 1e-8


def _load(name: str) -> dict[str, np.ndarray]:
    with np.load(FIXTURES / f"{name}.npz") as data:
        return {key: data[key] for key in data.files}


def _vehicles(fx: dict[str, np.ndarray]) -> list[dict]:
    return [
        {
            "lane": int(fx["lane"][k]),
            "x": float(fx["x"][k]),
            "speed": float(fx["speed"][k]),
            "target_speed": float(fx["target_speed"][k]),
            "timer": float(fx["timer"][k]),
            "controlled": bool(fx["controlled"][k]),
        }
        for k in range(fx["x"].size)
    ]


def _skylane_trace(fx: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return reference_trace(
        int(fx["lanes_count"]),
        _vehicles(fx),
        int(fx["steps"]),
        lane_changes=bool(fx["lane_changes"]),
        meta_actions=fx["meta_actions"] if fx["meta_actions"].size else None,
        target_speeds=tuple(fx["target_speeds"]),
    )


def _decision_steps(target_lane: np.ndarray) -> list[tuple[int, int, int]]:
    """(substep, vehicle, new target lane) of every target-lane change."""
    t, v = np.nonzero(np.diff(target_lane, axis=0))
    return [(int(a) + 1, int(b), int(target_lane[a + 1, b])) for a, b in zip(t, v, strict=True)]


def _crash_steps(crashed: np.ndarray) -> list[int | None]:
    """First substep at which each vehicle is crashed (None if never)."""
    return [int(np.argmax(c)) if c.any() else None for c in crashed.T]


def _assert_same_trace(ours: dict[str, np.ndarray], theirs: dict[str, np.ndarray]) -> None:
    assert ours["states"].shape == theirs["states"].shape
    assert ours["states"].shape[0] >= 301  # at least 300 substeps at 15 Hz
    xy_v = np.abs(ours["states"][..., [0, 1, 3]] - theirs["states"][..., [0, 1, 3]]).max()
    heading = np.abs(ours["states"][..., 2] - theirs["states"][..., 2]).max()
    assert xy_v <= POSITION_SPEED_TOL, f"position/speed deviate by {xy_v}"
    assert heading <= HEADING_TOL, f"heading deviates by {heading}"
    assert _decision_steps(ours["target_lane"]) == _decision_steps(theirs["target_lane"])
    assert _crash_steps(ours["crashed"]) == _crash_steps(theirs["crashed"])
    np.testing.assert_array_equal(ours["lane"], theirs["lane"])


def test_fixture_set_covers_the_issue() -> None:
    # car-following only, lane changes, a crash, lane counts 1, 2, 3, 5, scripted controlled vehicles
    fixtures = {name: _load(name) for name in NAMES}
    assert {int(fx["lanes_count"]) for fx in fixtures.values()} >= {1, 2, 3, 5}
    assert any(not fx["lane_changes"] for fx in fixtures.values())
    assert any(fx["hw_crashed"].any() for fx in fixtures.values())
    assert any(fx["controlled"].any() and fx["meta_actions"].size for fx in fixtures.values())
    with_changes = [n for n, fx in fixtures.items() if _decision_steps(fx["hw_target_lane"])]
    assert len(with_changes) >= 2


@pytest.mark.parametrize("name", NAMES)
def test_matches_highway_env_fixture(name: str) -> None:
    fx = _load(name)
    theirs = {key[3:]: fx[key] for key in fx if key.startswith("hw_")}
    _assert_same_trace(_skylane_trace(fx), theirs)


def test_reference_rollout_is_the_trace_states() -> None:
    fx = _load("follow_1lane")
    vehicles = _vehicles(fx)
    states = reference_rollout(1, vehicles, 300, lane_changes=False)
    assert states.shape == (301, len(vehicles), 4)
    np.testing.assert_allclose(states, fx["hw_states"], rtol=0, atol=POSITION_SPEED_TOL)
    # row 0 is the initial state: lane k centre at y = 4 k, heading 0
    np.testing.assert_array_equal(states[0, :, 0], fx["x"])
    np.testing.assert_array_equal(states[0, :, 1], 4.0 * fx["lane"])


@pytest.mark.reference
@pytest.mark.parametrize("name", NAMES)
def test_matches_live_highway_env(name: str) -> None:
    pytest.importorskip("highway_env")
    from skylane.traffic.hwenv import highway_env_trace

    fx = _load(name)
    kwargs = {
        "lane_changes": bool(fx["lane_changes"]),
        "meta_actions": fx["meta_actions"] if fx["meta_actions"].size else None,
        "target_speeds": tuple(fx["target_speeds"]),
    }
    theirs = highway_env_trace(int(fx["lanes_count"]), _vehicles(fx), int(fx["steps"]), **kwargs)
    _assert_same_trace(_skylane_trace(fx), theirs)


@pytest.mark.reference
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_live_highway_env_random_traffic(seed: int) -> None:
    """Random dense traffic, 4 lanes, 400 substeps: not hand-picked, so parity is not tuned to fixtures."""
    pytest.importorskip("highway_env")
    from skylane.traffic.hwenv import highway_env_trace

    rng = np.random.default_rng(seed)
    vehicles = []
    for k in range(12):
        vehicles.append(
            {
                "lane": int(rng.integers(4)),
                "x": 18.0 * k + float(rng.uniform(0, 4)),
                "speed": float(rng.uniform(15, 28)),
                "target_speed": float(rng.uniform(18, 32)),
                "timer": float(rng.uniform(0.01, 1.0)),
            }
        )
    ours = reference_trace(4, vehicles, 400)
    theirs = highway_env_trace(4, vehicles, 400)
    _assert_same_trace(ours, theirs)
