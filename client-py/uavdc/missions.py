"""The named mission sets: three disjoint ranges of episode seeds, the same for every scenario.

- ``paper``: the paper's protocol, 25 missions from seed 1 000 000 (the older tables' missions);
- ``validation``: 50 missions from 2 000 000, for choices made while training;
- ``test``: 100 missions from 3 000 000, never used for any choice: the figures to report.

The trainer's ``trainer eval --set NAME`` flies the same missions (its ``missions`` module holds the
same three; a test there reads this file). Training never flies one of them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MissionSet:
    """The episode seeds ``first_seed .. first_seed + count``."""

    name: str
    first_seed: int
    count: int

    @property
    def seeds(self) -> list[int]:
        """Every mission's episode seed, in order."""
        return list(range(self.first_seed, self.first_seed + self.count))


MISSION_SETS: dict[str, MissionSet] = {
    "paper": MissionSet("paper", 1_000_000, 25),
    "validation": MissionSet("validation", 2_000_000, 50),
    "test": MissionSet("test", 3_000_000, 100),
}


def mission_set(name: str) -> MissionSet:
    """The set called ``name`` (``paper``, ``validation`` or ``test``)."""
    try:
        return MISSION_SETS[name]
    except KeyError:
        raise ValueError(f"mission_set: unknown set {name!r}; expected one of {', '.join(MISSION_SETS)}") from None
