"""Fault plans for SITL runs: which frames to drop, delay, duplicate or corrupt, when to stop the
sensor stream and when to kill the firmware. Deterministic from the run's seed, so a failing fault
run can be replayed exactly; deadlines are in simulated time, like the firmware's watchdog.

Spec (one `--fault` per fault, or several joined with ','):
    drop:P[@A-B]      drop each simulator->firmware frame with probability P (SYNC included)
    delay:MS[@A-B]    deliver sensor frames MS of simulated time late (arrive stale)
    dup:P[@A-B]       send each frame twice with probability P (duplicate SYNC never steps twice)
    corrupt:P[@A-B]   with probability P, flip a payload bit (bad CRC) or change the length (bad DLC)
    stop@A-B          no sensor frames in steps [A, B) (the clock, SYNC, keeps running)
    kill@A-B          SIGKILL the firmware at step A, start it again at step B
A-B is a half-open step window; without it the fault covers the whole run ("@A" = from A on).
Windows need 0 <= A < B (an empty window is a fault that could never fire), probabilities lie in
[0, 1], a delay in (0, 1 h] of simulated time, and every number is finite (no nan, no inf).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

KINDS = ("drop", "delay", "dup", "corrupt", "stop", "kill")
MAX_DELAY_MS = 3_600_000  # an hour of simulated time: longer is no delay but a loss


class FaultSpecError(ValueError):
    """A --fault value that does not parse; the message says what was expected."""


@dataclass(frozen=True)
class Fault:
    kind: str
    value: float = 0.0
    start: int = 0
    end: int | None = None

    def active(self, step: int) -> bool:
        return step >= self.start and (self.end is None or step < self.end)

    def describe(self) -> str:
        win = (
            f"@{self.start}-{self.end}" if self.end is not None else (f"@{self.start}" if self.start else "")
        )
        val = f":{self.value:g}" if self.kind not in ("stop", "kill") else ""
        return f"{self.kind}{val}{win}"


def parse_faults(specs: list[str] | None) -> list[Fault]:
    """Every fault of `specs`, or FaultSpecError naming the item and the rule it broke.

    Checked before any firmware is built, so a typo costs one line, not a run: windows need
    0 <= A < B (an empty window would be a fault that can never fire), numbers must be finite.
    """
    out: list[Fault] = []
    for spec in specs or []:
        for item in filter(None, (s.strip() for s in spec.split(","))):
            head, _, window = item.partition("@")
            kind, _, value = head.partition(":")
            if kind not in KINDS:
                raise FaultSpecError(
                    f"unknown fault {kind!r} in {item!r}; expected one of {', '.join(KINDS)}"
                )
            start, end = 0, None
            if window:
                a, dash, b = window.partition("-")
                try:
                    start = int(a)
                    end = int(b) if dash and b else None
                except ValueError:
                    raise FaultSpecError(f"bad step window {window!r} in {item!r} (want A-B)") from None
                if start < 0:
                    raise FaultSpecError(f"step window {window!r} in {item!r} starts before step 0")
                if end is not None and end <= start:
                    raise FaultSpecError(
                        f"empty step window {window!r} in {item!r}: A-B covers steps A..B-1 and needs B > A"
                    )
            if kind in ("stop", "kill"):
                if value:
                    raise FaultSpecError(f"{kind} takes no value, only a window @A-B, got {item!r}")
                if not window or end is None:
                    raise FaultSpecError(f"{kind} needs a window @A-B with B > A, got {item!r}")
                out.append(Fault(kind, 0.0, start, end))
                continue
            try:
                v = float(value)
            except ValueError:
                raise FaultSpecError(f"{kind} needs a number, e.g. {kind}:0.1, got {item!r}") from None
            if not math.isfinite(v):
                raise FaultSpecError(f"{kind} needs a finite number, got {item!r}")
            if kind in ("drop", "dup", "corrupt") and not 0.0 <= v <= 1.0:
                raise FaultSpecError(f"{kind} probability must be in [0, 1], got {v:g} in {item!r}")
            if kind == "delay" and not 0 < v <= MAX_DELAY_MS:
                raise FaultSpecError(
                    f"delay needs milliseconds in (0, {MAX_DELAY_MS}], got {v:g} in {item!r}"
                )
            out.append(Fault(kind, v, start, end))
    return out


@dataclass
class Outgoing:
    """One simulator->firmware frame (or MAVLink datagram) as the fault plan decided to deliver it."""

    payload: bytes
    key: str  # what it is: "sync", "sensor"
    corrupt: str = ""  # "", "crc", "dlc"


@dataclass
class FaultPlan:
    """Applies faults step by step. `deliver` returns what goes on the wire now, in order.

    Besides the totals it keeps, per requested fault, how many steps of its window the run
    reached and how many frames it touched, so a report can say of each fault whether it fired.
    """

    faults: list[Fault]
    seed: int = 0
    rng: random.Random = field(init=False)
    held: list[tuple[int, Outgoing]] = field(default_factory=list)  # (release time ms, frame)
    dropped: int = 0
    duplicated: int = 0
    corrupted: int = 0
    delayed: int = 0
    suppressed: int = 0  # sensor frames not sent because the stream was stopped
    steps_active: list[int] = field(init=False)  # per fault: steps of its window the run reached
    touched: list[int] = field(init=False)  # per fault: frames it dropped/delayed/... (kill: 0)

    def __post_init__(self) -> None:
        self.rng = random.Random(0x5174 ^ self.seed)
        self.steps_active = [0] * len(self.faults)
        self.touched = [0] * len(self.faults)

    def _strongest(self, kind: str, step: int) -> int | None:
        """Index of the active fault of `kind` with the largest value (the one that decides)."""
        best: int | None = None
        for i, f in enumerate(self.faults):
            if f.kind == kind and f.active(step) and (best is None or f.value > self.faults[best].value):
                best = i
        return best

    def _value(self, i: int | None) -> float:
        return self.faults[i].value if i is not None else 0.0

    def any_active(self, step: int) -> bool:
        """True when some fault still acts at `step` (a failsafe may legitimately be ongoing)."""
        return any(f.active(step) for f in self.faults)

    def stopped(self, step: int) -> bool:
        return any(f.kind == "stop" and f.active(step) for f in self.faults)

    def kill_at(self, step: int) -> bool:
        return any(f.kind == "kill" and f.start == step for f in self.faults)

    def restart_at(self, step: int) -> bool:
        return any(f.kind == "kill" and f.end == step for f in self.faults)

    @property
    def firmware_down_steps(self) -> set[int]:
        s: set[int] = set()
        for f in self.faults:
            if f.kind == "kill" and f.end is not None:
                s.update(range(f.start, f.end))
        return s

    def deliver(self, step: int, now_ms: int, sensors: list[bytes], sync: bytes, corrupter) -> list[Outgoing]:
        """Frames to send this step. `corrupter(payload, how)` returns a corrupted copy."""
        for i, f in enumerate(self.faults):
            if f.active(step):
                self.steps_active[i] += 1
        out: list[Outgoing] = []
        # frames delayed earlier whose time has come go first (they are stale by now)
        due = [o for t, o in self.held if t <= now_ms]
        self.held = [(t, o) for t, o in self.held if t > now_ms]
        out.extend(due)
        frames: list[Outgoing] = []
        if self.stopped(step):
            self.suppressed += len(sensors)
            for i, f in enumerate(self.faults):
                if f.kind == "stop" and f.active(step):
                    self.touched[i] += len(sensors)
        else:
            frames = [Outgoing(s, "sensor") for s in sensors]
        frames.append(Outgoing(sync, "sync"))
        i_delay = self._strongest("delay", step)
        i_drop, i_dup, i_cor = (self._strongest(k, step) for k in ("drop", "dup", "corrupt"))
        delay_ms = self._value(i_delay)
        p_drop, p_dup, p_cor = self._value(i_drop), self._value(i_dup), self._value(i_cor)
        for o in frames:
            # the same number of draws per frame whatever the outcome keeps plans comparable
            r_drop, r_dup, r_cor, r_how = (
                self.rng.random(),
                self.rng.random(),
                self.rng.random(),
                self.rng.random(),
            )
            if r_drop < p_drop:
                self.dropped += 1
                self.touched[i_drop] += 1  # type: ignore[index]  # p_drop > 0: a drop fault is active
                continue
            if r_cor < p_cor:
                how = "crc" if r_how < 0.5 else "dlc"
                o = Outgoing(corrupter(o.payload, how), o.key, how)
                self.corrupted += 1
                self.touched[i_cor] += 1  # type: ignore[index]
            if delay_ms and o.key == "sensor":
                self.held.append((now_ms + int(delay_ms), o))
                self.delayed += 1
                self.touched[i_delay] += 1  # type: ignore[index]
                continue
            out.append(o)
            if r_dup < p_dup:
                out.append(Outgoing(o.payload, o.key, o.corrupt))
                self.duplicated += 1
                self.touched[i_dup] += 1  # type: ignore[index]
        return out

    def summary(self) -> dict[str, int]:
        return {
            "dropped": self.dropped,
            "duplicated": self.duplicated,
            "corrupted": self.corrupted,
            "delayed": self.delayed,
            "suppressed": self.suppressed,
        }
