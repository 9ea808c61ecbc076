"""Episode streams stay bit-identical: hashes of obs / reward / termination / info for fixed seeds.

Why: the shipped champion (champions/indoor.md) and every recorded evolution command replay
episodes, so a speed-up anywhere in sim/ (native LIDAR, sensor assembly, env bookkeeping, the
physics wrapper) must not change a single bit of what an env returns. The hashes below were
recorded with the numpy LIDAR (``ROVER_NATIVE=0``) *before* the native kernel and the env-step
speed-ups landed; both LIDAR paths must reproduce them.

The bits hold across machines only where the step path avoids CPU-dispatched arithmetic (BLAS
kernels, numpy's SIMD transcendental loops): the outdoor and plant hashes were re-recorded on
2026-12-18, when the terrain gradient left ``np.dot``/``np.exp`` for a plain sequential sum
(an AMD machine without AVX-512 gave other bits than the machine that recorded them; the
indoor ones, with no terrain, never moved). glibc's libm is part of the platform: it picks FMA
variants of sin/cos/exp on FMA-capable x86-64, which every machine here is.

The driver is closed loop (it reads the observation), so a changed observation also changes the
trajectory and every later hash. Info values are hashed through ``float.hex`` (every bit), in
insertion order.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from sim.baselines import make_baseline
from sim.envs import RoverIndoorEnv, RoverInspectionEnv, RoverRescueEnv
from sim.layout import make_layout

ENVS = {"indoor": RoverIndoorEnv, "rescue": RoverRescueEnv, "inspection": RoverInspectionEnv}
# (scenario, lidar_sectors, goal_mode, seeds, steps per episode, max_time_s or None, driver)
CASES = [
    ("indoor", None, "beacons", (0, 3), 300, None, "script"),
    ("indoor", 16, "vector", (1,), 300, None, "script"),
    ("indoor", 16, "beacons", (2,), 300, 12.0, "script"),  # truncations
    ("rescue", None, "beacons", (0,), 250, None, "script"),
    ("rescue", 16, "vector", (1,), 250, None, "script"),
    ("inspection", None, "beacons", (0,), 250, None, "script"),
    ("inspection", 16, "vector", (1,), 250, None, "script"),
    # the scenarios' heuristics read ``sensors.last_ranges`` (privileged users of the scan)
    ("indoor", None, "beacons", (4,), 300, None, "heuristic"),
    ("rescue", None, "beacons", (4,), 300, None, "heuristic"),
    ("inspection", None, "beacons", (4,), 200, None, "heuristic"),
]

# recorded before the speed-ups, numpy LIDAR path (see the module docstring)
EXPECTED = {
    "indoor-r720-beacons": "54e4494ec0c2ce106400f3390f46d3f4872e8110013eb58f08b23aeba955aa0f",
    "indoor-s16-vector": "e26fcb63bf73340a21a1a6fff2eca0733a51b57193d59fca77162e361608754c",
    "indoor-s16-beacons": "02ecdbed4a101d4f961254d8e10aaf8c2a4fd278ca4b1a1d103191e2fe439201",
    "rescue-r720-beacons": "55266804b0001ee874ecd52f3d10949815460ee70c9efa2e22df216fc6c285fb",
    "rescue-s16-vector": "ac822d1975cae1842a43bc9bef3c683abba7d19af6073eace2a354587064da5d",
    "inspection-r720-beacons": "df41bc08a1f60177a21e0ac59ede5b71b2f03639a7b826ed8895140372f68606",
    "inspection-s16-vector": "73cb269046ebe07f38100b4d4121f85af551506a3342585ad33bb94e42afd7e8",
    "indoor-r720-beacons-heuristic": "c7f0d9b55b7292a00f0d7c09a8d3b613917b0d6909850fcc9a6891fbb6c3b66b",
    "rescue-r720-beacons-heuristic": "3dd835132d3fe4c217123c02893c282c3f91f25a63ef0a010ad7d2d6fe549646",
    "inspection-r720-beacons-heuristic": "cf5f17c29d23f1c8bf0f4178be297ba712ace52bd4e3de69fe6d615ddd2b0609",
}


def _canon(value: object) -> str:
    """Every bit of an info value, in a stable text form."""
    if isinstance(value, dict):
        return "{" + ",".join(f"{k!r}:{_canon(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_canon(v) for v in value) + "]"
    if isinstance(value, (bool, np.bool_)):
        return f"{type(value).__name__}:{bool(value)}"
    if isinstance(value, (float, np.floating)):
        return f"{type(value).__name__}:{float(value).hex()}"
    if isinstance(value, (int, np.integer)):
        return f"{type(value).__name__}:{int(value)}"
    if isinstance(value, np.ndarray):
        return f"nd:{value.dtype.str}:{value.shape}:{value.tobytes().hex()}"
    return f"{type(value).__name__}:{value!r}"


def _drive(obs: np.ndarray, k: int, lidar_width: int) -> np.ndarray:
    """Scripted, closed-loop: cruise and weave, slow down and turn away when something is ahead."""
    ahead = float(np.min(obs[:max(1, lidar_width // 16)]))
    left = float(np.min(obs[lidar_width // 8: lidar_width // 4]))
    right = float(np.min(obs[3 * lidar_width // 4: 7 * lidar_width // 8]))
    if ahead < 0.08:
        return np.array([0.15, 0.9 if left >= right else -0.9])
    turn = 0.35 * math.sin(0.05 * k) + (0.4 if left > right else -0.4) * (ahead < 0.3)
    return np.array([0.9 if ahead > 0.2 else 0.4, turn])


def stream_hash(scenario: str, sectors: int | None, goal: str, seeds: tuple[int, ...], steps: int,
                max_time_s: float | None = None, driver: str = "script") -> str:
    """sha256 over reset + every step's (obs, reward, terminated, truncated, info), all seeds."""
    layout = make_layout(scenario, lidar_sectors=sectors, goal_mode=goal)
    kwargs = {} if max_time_s is None else {"max_time_s": max_time_s}
    env = ENVS[scenario](layout=layout, **kwargs)
    h = hashlib.sha256()
    heuristic = make_baseline(env, kind="planner") if driver == "heuristic" else None
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        if heuristic is not None:
            heuristic.reset()
        h.update(obs.dtype.str.encode() + str(obs.shape).encode() + obs.tobytes())
        h.update(_canon(info).encode())
        for k in range(steps):
            action = heuristic(obs) if heuristic is not None else _drive(obs, k, layout.lidar_width)
            obs, reward, terminated, truncated, info = env.step(action)
            h.update(obs.dtype.str.encode() + str(obs.shape).encode() + obs.tobytes())
            h.update(_canon((reward, terminated, truncated)).encode())
            h.update(_canon(info).encode())
            if terminated or truncated:
                obs, info = env.reset(seed=seed + 100)
                if heuristic is not None:
                    heuristic.reset()
                h.update(obs.tobytes() + _canon(info).encode())
    return h.hexdigest()


def _name(case: tuple) -> str:
    scenario, sectors, goal = case[:3]
    name = f"{scenario}-{'r720' if sectors is None else f's{sectors}'}-{goal}"
    return name + ("-heuristic" if case[-1] == "heuristic" else "")


@pytest.mark.parametrize("native", ["0", "1"])
@pytest.mark.parametrize("case", CASES, ids=_name)
def test_episode_streams_are_bit_identical_to_the_recorded_ones(case, native, monkeypatch):
    monkeypatch.setenv("ROVER_NATIVE", native)
    assert stream_hash(*case) == EXPECTED[_name(case)]


if __name__ == "__main__":  # print the hashes (how EXPECTED was recorded)
    for case in CASES:
        print(f'    "{_name(case)}": "{stream_hash(*case)}",')
