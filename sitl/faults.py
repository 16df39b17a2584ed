"""Network fault injection for the emulators: loss, delay, duplication, reordering and corruption.

    spec = FaultSpec.parse("loss=0.3,reorder=0.2")      # or FaultSpec(loss=0.3, reorder=0.2)
    plan = FaultPlan(spec, seed=1)
    for delay_s, data in plan.plan(datagram): ...       # what to send, and when (seconds from now)

A plan is pure and seeded: the same seed gives the same faults.  ``reorder`` delays a datagram by
``reorder_s`` more, so datagrams sent after it overtake it; ``duplicate`` sends a second copy
``dup_gap_s`` later; ``corrupt`` flips one to eight random bytes.
"""

from __future__ import annotations

import dataclasses
import random
from dataclasses import dataclass

from companion.config import require
from companion.errors import ConfigError


@dataclass(frozen=True)
class FaultSpec:
    loss: float = 0.0        # probability a datagram is dropped
    delay_s: float = 0.0     # added to every datagram
    jitter_s: float = 0.0    # uniform 0..jitter_s added
    duplicate: float = 0.0   # probability of a second copy
    reorder: float = 0.0     # probability of being held back by reorder_s
    reorder_s: float = 0.15
    dup_gap_s: float = 0.02
    corrupt: float = 0.0     # probability of random byte flips

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            v = getattr(self, name)
            require(isinstance(v, (int, float)) and 0.0 <= v <= 1.0, f"fault {name} must be in 0..1, got {v!r}")
        for name in ("delay_s", "jitter_s", "reorder_s", "dup_gap_s"):
            v = getattr(self, name)
            require(isinstance(v, (int, float)) and 0.0 <= v <= 10.0, f"fault {name} must be in 0..10 s, got {v!r}")

    @property
    def active(self) -> bool:
        return any((self.loss, self.delay_s, self.jitter_s, self.duplicate, self.reorder, self.corrupt))

    @staticmethod
    def parse(text: str) -> "FaultSpec":
        """``"loss=0.3,delay_s=0.05,reorder=0.2"`` (keys are the field names)."""
        names = {f.name for f in dataclasses.fields(FaultSpec)}
        kwargs: dict[str, float] = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, value = part.partition("=")
            require(bool(sep) and key in names, f"fault {part!r}: write KEY=VALUE with KEY one of {sorted(names)}")
            try:
                kwargs[key] = float(value)
            except ValueError:
                raise ConfigError(f"fault {key}={value!r} must be a number") from None
        return FaultSpec(**kwargs)


class FaultPlan:
    """Decides, per datagram, what is sent and when (see the module docstring)."""

    def __init__(self, spec: FaultSpec, seed: int = 0):
        self.spec = spec
        self.rng = random.Random(seed)
        self.dropped = self.duplicated = self.reordered = self.corrupted = 0

    def plan(self, data: bytes) -> list[tuple[float, bytes]]:
        s, r = self.spec, self.rng
        if not s.active:
            return [(0.0, data)]
        if r.random() < s.loss:
            self.dropped += 1
            return []
        delay = s.delay_s + (r.uniform(0.0, s.jitter_s) if s.jitter_s else 0.0)
        if s.reorder and r.random() < s.reorder:
            delay += s.reorder_s
            self.reordered += 1
        if s.corrupt and r.random() < s.corrupt and data:
            buf = bytearray(data)
            for _ in range(r.randint(1, 8)):
                buf[r.randrange(len(buf))] = r.randrange(256)
            data = bytes(buf)
            self.corrupted += 1
        out = [(delay, data)]
        if s.duplicate and r.random() < s.duplicate:
            out.append((delay + s.dup_gap_s, data))
            self.duplicated += 1
        return out


__all__ = ["FaultPlan", "FaultSpec"]
