"""How often the background changes lanes: the lane-change profiles both simulators share.

A scenario picks one with ``<traffic lane_changes="...">`` (or
``Scenario.with_overrides(lane_changes=...)``); each profile sets SUMO's LC2013 parameters
on every vehicle type of the background (the route file's, or the generated ``density=``
type) and highway-env's MOBIL threshold for the twin's background, so that the two
simulators keep changing lanes alike:

- ``highway-env`` (the default): the route file's own LC2013 settings (the shipped files:
  ``lcSpeedGain="0.1" lcKeepRight="0.25"``, set to change lanes as often, and to each side,
  as highway-v0's MOBIL drivers) and upstream's MOBIL (least acceleration gain 0.2 m/s^2).
  Measured on ``4lane``: 0.43 (SUMO) and 0.37 (twin) lane changes per vehicle-km, 3.5x and
  3.0x highD's (``docs/results/traffic_realism.md``).
- ``highd``: fewer changes for speed and to the right in SUMO, a higher MOBIL threshold in
  the twin, calibrated on seeds 0-2 towards highD's 0.124 lane changes per vehicle-km
  (Krajewski et al., ITSC 2018: 5,600 complete lane changes in 45,000 km). On seeds 0-9:
  SUMO 0.150 (1.2x), the twin 0.224 (1.8x, outside the 1.5x aimed at);
  the calibration and the figures are in ``docs/notes/lane-changes-highd.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

UPSTREAM_MIN_GAIN = 0.2
"""highway-env's ``IDMVehicle.LANE_CHANGE_MIN_ACC_GAIN`` (m/s^2), its MOBIL threshold
(``tests/test_traffic_realism.py`` holds it against the installed highway-env)."""


@dataclass(frozen=True)
class LaneChangeProfile:
    """LC2013 attributes for SUMO's background types and MOBIL's threshold for the twin's."""

    lc2013: dict[str, str] = field(default_factory=dict)
    """vType attributes set on every background type (empty: the route file's own)."""
    mobil_min_gain: float = UPSTREAM_MIN_GAIN
    """MOBIL's least acceleration gain (m/s^2) for a lane change (upstream: 0.2)."""


PROFILES: dict[str, LaneChangeProfile] = {
    "highway-env": LaneChangeProfile(),
    "highd": LaneChangeProfile(lc2013={"lcSpeedGain": "0.055", "lcKeepRight": "0.135"},
                               mobil_min_gain=0.3),
}
"""Every lane-change profile by name; the XSD's ``laneChanges`` type lists the same names."""
DEFAULT = "highway-env"


def profile(name: str) -> LaneChangeProfile:
    """The profile named ``name``; ``ValueError`` naming the choices otherwise."""
    if name not in PROFILES:
        raise ValueError(f"lane_changes={name!r}; use one of {', '.join(PROFILES)}")
    return PROFILES[name]


__all__ = ["DEFAULT", "PROFILES", "UPSTREAM_MIN_GAIN", "LaneChangeProfile", "profile"]
