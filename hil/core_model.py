"""Python mirror of `fw_core.c`: what the firmware must do with the frames it actually received.

The harness feeds it every frame it delivered (after fault injection) and the reference network,
so each step it knows the mode, the command and every counter the firmware has to report. The
firmware's reply is then compared for equality, not plausibility. Keep in step with fw_core.c.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from hil import wire


@dataclass
class CoreModel:
    """State of the firmware core; see fw_core.h for the meaning of each field."""

    num_inputs: int
    num_parts: int
    deadline_ms: int
    activate: Callable[[Sequence[float]], Sequence[float]]
    reset_net: Callable[[], None] | None = None
    staging: list[float] = field(default_factory=list)
    have: set[int] = field(default_factory=set)
    staging_key: int = 0
    have_frame: bool = False
    last_frame: int = 0
    ever_complete: bool = False
    last_complete_ms: int = 0
    boot_ms: int = 0
    state: int = wire.STATE_BOOT
    mode: int = wire.MODE_BOOT
    cmd_v: float = 0.0
    cmd_w: float = 0.0
    malformed: int = 0
    gaps: int = 0
    duplicates: int = 0
    stale: int = 0
    restarts: int = 0
    failsafe_count: int = 0
    activations: int = 0
    last_inputs: list[float] | None = None
    last_outputs: list[float] | None = None

    def __post_init__(self) -> None:
        self.staging = [0.0] * self.num_inputs
        if self.reset_net:
            self.reset_net()

    def part(
        self,
        index: int,
        key: int,
        first: int,
        values: Sequence[float],
        also: tuple[int, Sequence[float]] | None = None,
    ) -> None:
        """`also`: a second input range of the same part (fw_core_part2; MAVLink ATTITUDE's tilt)."""
        if self.have and key != self.staging_key:
            self.stale += len(self.have)
            self.have.clear()
        self.staging_key = key
        if index in self.have:
            self.duplicates += 1
            return
        self.staging[first : first + len(values)] = list(values)
        if also is not None:
            self.staging[also[0] : also[0] + len(also[1])] = list(also[1])
        self.have.add(index)

    def sync(self, frame: int, time_ms: int, expected_key: int) -> bool:
        """Close the exchange; False for a duplicate SYNC (no reply is sent)."""
        if self.have_frame and frame == self.last_frame:
            self.duplicates += 1
            return False
        if self.have_frame and frame < self.last_frame:
            self.restarts += 1
            if self.reset_net:
                self.reset_net()
            self.ever_complete = False
            self.boot_ms = time_ms
            self.state = wire.STATE_BOOT
            self.cmd_v = self.cmd_w = 0.0
        elif self.have_frame and frame > self.last_frame + 1:
            self.gaps += frame - self.last_frame - 1
        if not self.have_frame:
            self.boot_ms = time_ms
        self.have_frame = True
        self.last_frame = frame
        complete = len(self.have) == self.num_parts and self.staging_key == expected_key
        if not complete and self.have:
            self.stale += len(self.have)
        self.last_inputs = None
        if complete:
            inputs = list(self.staging)
            out = list(self.activate(inputs))
            self.activations += 1
            self.last_inputs, self.last_outputs = inputs, out
            self.cmd_v = wire.clip_command(out[0])
            self.cmd_w = wire.clip_command(out[1])
            self.mode = wire.MODE_FRESH
            self.state = wire.STATE_OK
            self.ever_complete = True
            self.last_complete_ms = time_ms
        else:
            ref = self.last_complete_ms if self.ever_complete else self.boot_ms
            age = (time_ms - ref) & 0xFFFFFFFF
            if age < self.deadline_ms:
                self.mode = wire.MODE_HOLD if self.ever_complete else wire.MODE_BOOT
                if not self.ever_complete:
                    self.cmd_v = self.cmd_w = 0.0
            else:
                self.mode = wire.MODE_FAILSAFE
                self.cmd_v = self.cmd_w = 0.0
                if self.state != wire.STATE_FAILSAFE:
                    self.failsafe_count += 1
                    self.state = wire.STATE_FAILSAFE
        self.have.clear()
        return True

    def counters(self) -> dict[str, int]:
        return {
            "malformed": self.malformed,
            "gaps": self.gaps,
            "duplicates": self.duplicates,
            "stale": self.stale,
            "restarts": self.restarts,
            "failsafe_count": self.failsafe_count,
        }
