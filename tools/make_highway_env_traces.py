"""Write highway-env reference traces for skylane's traffic parity tests (tests/fixtures/highway_env/*.npz).

Needs the optional ``[reference]`` extra (highway-env 1.12.1). Each fixture stores the scenario (vehicles,
lanes, steps, meta-actions) and highway-env's trace of it (keys ``hw_states`` [steps + 1, n, 4] x, y,
heading, speed; ``hw_lane``, ``hw_target_lane``, ``hw_crashed`` [steps + 1, n]). The parity tests replay
the scenario on skylane's engine (``skylane.traffic.reference_trace``) and compare.

    python tools/make_highway_env_traces.py [--out tests/fixtures/highway_env]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from skylane.traffic.hwenv import highway_env_trace


def _vehicle(
    lane: int, x: float, speed: float, target_speed: float, timer: float, controlled: bool = False
) -> dict:
    return {
        "lane": lane,
        "x": x,
        "speed": speed,
        "target_speed": target_speed,
        "timer": timer,
        "controlled": controlled,
    }


SCENARIOS: dict[str, dict] = {
    # one lane: pure IDM car following, a slow leader and a platoon closing in
    "follow_1lane": {
        "lanes_count": 1,
        "steps": 300,
        "lane_changes": False,
        "vehicles": [
            _vehicle(0, 0.0, 25.0, 30.0, 0.0),
            _vehicle(0, 25.0, 24.0, 28.0, 0.0),
            _vehicle(0, 60.0, 22.0, 26.0, 0.0),
            _vehicle(0, 110.0, 15.0, 15.0, 0.0),
        ],
    },
    # two lanes, lane changes off: a fast vehicle rear-ends a stopped one (IDM cannot brake in time)
    "crash_2lanes": {
        "lanes_count": 2,
        "steps": 300,
        "lane_changes": False,
        "vehicles": [
            _vehicle(0, 0.0, 30.0, 30.0, 0.1),
            _vehicle(0, 22.0, 0.0, 0.01, 0.1),
            _vehicle(1, 5.0, 25.0, 25.0, 0.4),
            _vehicle(1, 50.0, 24.0, 24.0, 0.2),
        ],
    },
    # three lanes with MOBIL: overtaking of slow leaders, changes in both directions
    "lane_changes_3lanes": {
        "lanes_count": 3,
        "steps": 450,
        "lane_changes": True,
        "vehicles": [
            _vehicle(1, 0.0, 25.0, 30.0, 0.0),
            _vehicle(1, 30.0, 20.0, 20.0, 0.3),
            _vehicle(0, 15.0, 22.0, 28.0, 0.5),
            _vehicle(2, 45.0, 18.0, 18.0, 0.7),
            _vehicle(0, 70.0, 19.0, 19.0, 0.9),
            _vehicle(2, -20.0, 27.0, 30.0, 0.15),
        ],
    },
    # five lanes, dense mixed traffic with lane changes
    "dense_5lanes": {
        "lanes_count": 5,
        "steps": 450,
        "lane_changes": True,
        "vehicles": [
            _vehicle(lane, x, speed, target, timer)
            for lane, x, speed, target, timer in [
                (0, 10.0, 21.0, 27.0, 0.05),
                (1, 0.0, 24.0, 29.0, 0.0),
                (1, 28.0, 19.0, 21.0, 0.45),
                (2, 14.0, 23.0, 23.0, 0.8),
                (2, 40.0, 17.0, 17.0, 0.25),
                (3, 5.0, 26.0, 30.0, 0.6),
                (3, 33.0, 20.0, 22.0, 0.35),
                (4, 20.0, 22.0, 25.0, 0.95),
                (4, 55.0, 16.0, 16.0, 0.55),
                (0, 60.0, 18.0, 18.0, 0.7),
            ]
        ],
    },
    # controlled MDPVehicles (skylane's set-points 5..20 m/s) driven by a scripted meta-action sequence,
    # with IDM/MOBIL background traffic; includes clipped lane changes at the outer lanes
    "controlled_3lanes": {
        "lanes_count": 3,
        "steps": 330,
        "lane_changes": True,
        "target_speeds": (5.0, 10.0, 15.0, 20.0),
        "vehicles": [
            _vehicle(1, 0.0, 10.0, 10.0, 0.0, controlled=True),
            _vehicle(2, 20.0, 15.0, 15.0, 0.0, controlled=True),
            _vehicle(0, 40.0, 12.0, 14.0, 0.3),
            _vehicle(1, 60.0, 9.0, 11.0, 0.7),
            _vehicle(2, -15.0, 16.0, 18.0, 0.5),
        ],
        # slot s applies row s (0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER, -1 none)
        "meta_actions": [
            [3, 2],
            [0, 2],
            [1, 4],
            [2, 0],
            [3, 0],
            [4, 1],
            [0, 3],
            [0, 3],
            [2, -1],
            [1, 2],
            [4, 4],
            [3, 1],
            [2, 0],
            [2, 0],
            [1, 3],
            [0, 4],
            [3, 2],
            [1, 1],
            [4, 0],
            [2, 3],
            [1, 1],
            [0, 2],
        ],
    },
}


def scenario_arrays(spec: dict) -> dict[str, np.ndarray]:
    """The scenario fields as arrays (the fixture's input half)."""
    vehicles = spec["vehicles"]
    out = {
        key: np.array([v[key] for v in vehicles]) for key in ("lane", "x", "speed", "target_speed", "timer")
    }
    out["lane"] = out["lane"].astype(np.int64)
    out["controlled"] = np.array([v["controlled"] for v in vehicles], dtype=bool)
    out["lanes_count"] = np.int64(spec["lanes_count"])
    out["steps"] = np.int64(spec["steps"])
    out["lane_changes"] = np.bool_(spec["lane_changes"])
    out["target_speeds"] = np.array(spec.get("target_speeds", (20.0, 25.0, 30.0)), dtype=np.float64)
    n_controlled = int(out["controlled"].sum())
    out["meta_actions"] = np.array(spec.get("meta_actions", np.zeros((0, n_controlled))), dtype=np.int64)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("tests/fixtures/highway_env"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, spec in SCENARIOS.items():
        inputs = scenario_arrays(spec)
        trace = highway_env_trace(
            spec["lanes_count"],
            spec["vehicles"],
            spec["steps"],
            lane_changes=spec["lane_changes"],
            meta_actions=inputs["meta_actions"] if inputs["meta_actions"].size else None,
            target_speeds=tuple(inputs["target_speeds"]),
        )
        path = args.out / f"{name}.npz"
        np.savez_compressed(path, **inputs, **{f"hw_{key}": value for key, value in trace.items()})
        changes = np.flatnonzero(np.diff(trace["target_lane"], axis=0).any(axis=1)) + 1
        crash = np.flatnonzero(trace["crashed"].any(axis=1))
        print(
            f"{path}: {len(spec['vehicles'])} vehicles, {spec['steps']} substeps, "
            f"target-lane changes at {changes.tolist()}, "
            f"first crash at {crash[0] if crash.size else None}"
        )


if __name__ == "__main__":
    main()
