"""Failure causes: one cause for every episode, from its per-step log (docs/design.md §7.1).

:func:`classify` reads an :class:`~follow_env.metrics.EpisodeLog` and returns ``"none"`` for a
successful episode (the ``success`` metric is 1), else exactly one of the causes below. The
first event that made the episode fail decides; a simulation fault wins over everything.

Events, each at a control step ``k`` (50 ms rows of the log):

* **contact**: the first step whose ``contact`` column is not :attr:`Contact.NONE`, i.e. the
  robot's first counted contact begin of the episode (``follow_env.world.world``: what it hit
  and whether the robot's world velocity along the contact normal exceeded
  ``TOWARD_SPEED`` = 0.05 m/s toward the other body);
* **lost**: the first step at which the current run of steps without a detection exceeds the
  allowed gap (``run * dt > allowed_gap``, the same test as ``success``); its cause is the
  majority camera :class:`~follow_env.sensors.camera.Sight` reason over the steps of that run
  (out of range / out of view / occluded; the random detector misses do not vote), ties broken
  by the reason at the crossing step, then in the order range, view, occlusion;
* **stuck**: the first step ``k >= w`` (``w = round(stuck_time / dt)``) at which, over the last
  ``w`` steps, the robot's displacement along the start direction to the person is below
  ``stuck_progress`` while the person-robot centre distance grew by more than ``stuck_away``
  and is now above ``Ds``, and the camera saw the person in at least half of those steps (the
  robot saw it walk away and did not follow; a person never seen is a lost cause, not this one).
  ``stuck_time`` defaults to 3 s: shorter than the 5 s lost gap, so a robot pinned by the field
  is named before the person walks out of sight, and long enough for the follow loop to start
  after the person sets off.

The earliest event decides; at the same step a contact comes before stuck, stuck before lost.

==================  ================================================================
cause               rule
==================  ================================================================
none                the episode succeeded (``success`` = 1)
sim_fault           the log holds a fault (physics fault or non-finite reward); or a
                    failed episode with no event that did not end normally: empty,
                    cut short (neither terminated nor truncated), or terminated with
                    no contact and no gap over the limit
hit_static          first event a contact with a static obstacle (box, circle, wall),
                    or a counted collision the log does not attribute (see below)
hit_pedestrian      first event a contact with a pedestrian, robot moving toward it
hit_by_pedestrian   first event a contact with a pedestrian, robot stopped or moving
                    away (the pedestrian walked into it)
hit_person          first event a contact with the followed person
lost_occluded       first event a lost gap over the limit, mostly occluded
lost_out_of_view    ... mostly outside the field of view (or only detector misses,
                    probability ``miss_prob ** run``, < 1e-100 at the defaults)
lost_out_of_range   ... mostly beyond (or closer than) the camera's range limits
stuck               first event ``stuck_time`` without progress toward the person
                    while it walks away (see above)
==================  ================================================================

Every failed episode gets a cause: a contact counted by the world always has its contact row
(a hand-built log that counts collisions but records no contact row, e.g. one filled with
``EpisodeLog.record`` without ``contact``, is read as a static contact at its last step: with
``terminate_on_collision`` the contact ends the episode), a detection gap over the limit is
always a lost event, and what is left (not run to its end with no event: the env's fault and
non-finite-reward truncations, an empty or cut-short log) is ``sim_fault``. The env's
terminations are the first contact (``terminate_on_collision``) and the lost timer
(``lost_timeout``), both events.

Only numpy and the camera's reason codes are imported (never gymnasium or pymunk).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np

from follow_env.sensors.camera import Sight

if TYPE_CHECKING:
    from follow_env.metrics import EpisodeLog

__all__ = ["CAUSES", "Contact", "StuckRule", "classify", "count_causes",
           "failure_events"]

CAUSES = ("none", "hit_static", "hit_pedestrian", "hit_by_pedestrian", "hit_person",
          "lost_occluded", "lost_out_of_view", "lost_out_of_range", "stuck", "sim_fault")
"""Every value :func:`classify` returns, in table order."""


class Contact(IntEnum):
    """The ``contact`` column of a log row: the kind of the first counted contact begin of the
    step (the env maps the world's ``CollisionType`` onto it)."""

    NONE = 0
    STATIC = 1
    PEDESTRIAN = 2
    PERSON = 3


_LOST_CAUSE = {Sight.OUT_OF_RANGE: "lost_out_of_range", Sight.OUT_OF_VIEW: "lost_out_of_view",
               Sight.OCCLUDED: "lost_occluded"}
_LOST_ORDER = (Sight.OUT_OF_RANGE, Sight.OUT_OF_VIEW, Sight.OCCLUDED)  # tie order


@dataclass(frozen=True)
class StuckRule:
    """The ``stuck`` event (module docstring).

    Attributes:
        stuck_time: window T without progress [s] (> 0; at least one control step).
        stuck_progress: least displacement toward the person over T that counts as progress
            [m] (>= 0).
        stuck_away: least growth of the person-robot centre distance over T that counts as
            the person walking away [m] (>= 0).
    """

    stuck_time: float = 3.0
    stuck_progress: float = 0.05
    stuck_away: float = 0.2

    def __post_init__(self) -> None:
        for name in ("stuck_time", "stuck_progress", "stuck_away"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) \
                    or not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name}: must be a finite number >= 0, got {value!r}")
        if self.stuck_time <= 0.0:
            raise ValueError(f"stuck_time: must be > 0 [s], got {self.stuck_time!r}")


@dataclass(frozen=True)
class Events:
    """The first step of each failure event of one episode (``None``: it did not happen).

    Attributes:
        contact: first step with a contact; ``contact_kind``: its :class:`Contact`;
            ``contact_toward``: the robot moved toward the other body.
        lost: step at which the lost gap crossed the limit; ``lost_cause``: its cause.
        stuck: first step of the stuck event.
    """

    contact: int | None
    contact_kind: Contact
    contact_toward: bool
    lost: int | None
    lost_cause: str
    stuck: int | None


def _column(log: EpisodeLog, name: str, n: int, dtype: type) -> np.ndarray:
    """A per-step column of the log as an (n,) array; a missing column is all zeros."""
    values = getattr(log, name, None)
    if values is None or len(values) == 0:
        return np.zeros(n, dtype=dtype)
    array = np.asarray(values)
    if array.shape[0] != n:
        raise ValueError(f"{name}: {array.shape[0]} rows, the log has {n} steps")
    return array.astype(dtype)


def _lost_step(seen: np.ndarray, dt: float, allowed_gap: float) -> tuple[int | None, int]:
    """(step at which a run of misses first exceeds the gap or None, first step of that run)."""
    run = 0
    for k, s in enumerate(seen):
        run = 0 if s else run + 1
        if run and run * dt > allowed_gap + 1e-9:
            return k, k - run + 1
    return None, 0


def _lost_cause(reasons: np.ndarray) -> str:
    """Majority geometric reason of a run of misses, the last entry being the crossing step
    (module docstring)."""
    votes = {r: int(np.count_nonzero(reasons == r)) for r in _LOST_ORDER}
    best = max(votes.values())
    if best == 0:
        return "lost_out_of_view"  # only detector misses
    leaders = [r for r in _LOST_ORDER if votes[r] == best]
    last = int(reasons[-1])
    return _LOST_CAUSE[Sight(last) if last in leaders else leaders[0]]


def _stuck_step(robot: np.ndarray, person: np.ndarray, seen: np.ndarray, Ds: float, dt: float,
                rule: StuckRule) -> int | None:
    """First step of the stuck event (module docstring) or None."""
    w = max(1, round(rule.stuck_time / dt))
    if len(robot) <= w:
        return None
    count = np.concatenate(([0], np.cumsum(seen)))
    seen_in_window = count[w + 1:] - count[1:-w]  # steps k-w+1 .. k
    start, end = robot[:-w], robot[w:]
    to_person = person[:-w] - start
    dist0 = np.hypot(*to_person.T)
    dist1 = np.hypot(*(person[w:] - end).T)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = to_person / dist0[:, None]
    progress = np.sum((end - start) * unit, axis=1)
    hit = (dist0 > 1e-9) & (progress < rule.stuck_progress) \
        & (dist1 - dist0 > rule.stuck_away) & (dist1 > Ds) & (2 * seen_in_window >= w)
    k = np.flatnonzero(hit)
    return int(k[0]) + w if len(k) else None


def failure_events(log: EpisodeLog, rule: StuckRule | None = None) -> Events:
    """The first step of each failure event in ``log`` (see the module docstring).

    Raises:
        ValueError: a per-step column whose length is not the log's, naming it.
    """
    rule = rule or StuckRule()
    n = len(log)
    contact = _column(log, "contact", n, np.int64)
    toward = _column(log, "contact_toward", n, bool)
    reasons = _column(log, "camera_reason", n, np.int64)
    seen = _column(log, "seen", n, bool)
    hits = np.flatnonzero(contact != Contact.NONE)
    first = int(hits[0]) if len(hits) else None
    lost, run_start = _lost_step(seen, log.dt, log.allowed_gap)
    lost_cause = _lost_cause(reasons[run_start:lost + 1]) if lost is not None else ""
    stuck = _stuck_step(np.asarray(log.robot_xy, dtype=float).reshape(-1, 2),
                        np.asarray(log.person_xy, dtype=float).reshape(-1, 2), seen, log.Ds,
                        log.dt, rule) if n else None
    return Events(contact=first,
                  contact_kind=Contact(int(contact[first])) if first is not None
                  else Contact.NONE,
                  contact_toward=bool(toward[first]) if first is not None else False,
                  lost=lost, lost_cause=lost_cause, stuck=stuck)


def _contact_cause(kind: Contact, toward: bool) -> str:
    if kind == Contact.STATIC:
        return "hit_static"
    if kind == Contact.PERSON:
        return "hit_person"
    return "hit_pedestrian" if toward else "hit_by_pedestrian"


def classify(log: EpisodeLog, success: bool | None = None, rule: StuckRule | None = None
             ) -> str:
    """The failure cause of one episode: ``"none"`` or one of :data:`CAUSES` (module
    docstring table).

    Args:
        log: the episode's per-step log (``contact``, ``contact_toward``, ``camera_reason``,
            ``fault`` as the env records them; a hand-built log may leave them out).
        success: the episode's ``success`` metric (computed by
            :func:`~follow_env.metrics.episode_metrics` when ``None``).
        rule: the stuck event's parameters (default :class:`StuckRule`).

    Raises:
        ValueError: a per-step column of the wrong length, naming it.
    """
    if getattr(log, "fault", None):
        return "sim_fault"
    if success is None:
        from follow_env.metrics import episode_metrics

        success = bool(episode_metrics(log)["success"])
    if success:
        return "none"
    events = failure_events(log, rule)
    if log.collisions > 0 and events.contact is None and len(log):
        events = replace(events, contact=len(log) - 1, contact_kind=Contact.STATIC,
                         contact_toward=False)  # counted but not attributed (docstring)
    steps = [(k, order, cause) for k, order, cause in (
        (events.contact, 0, None), (events.stuck, 1, "stuck"), (events.lost, 2,
                                                                 events.lost_cause))
        if k is not None]
    if not steps:
        return "sim_fault"
    _, order, cause = min(steps)
    if order == 0:
        return _contact_cause(events.contact_kind, events.contact_toward)
    return cause


def count_causes(causes: Iterable[str | None]) -> dict[str, int]:
    """How many episodes had each cause: every name of :data:`CAUSES` (zeros included), in
    table order; ``None`` entries (a row without a ``failure`` field) are not counted.

    Raises:
        ValueError: ``failure``: a value that is not one of :data:`CAUSES`.
    """
    counts = dict.fromkeys(CAUSES, 0)
    for cause in causes:
        if cause is None:
            continue
        if cause not in counts:
            raise ValueError(f"failure: unknown cause {cause!r}; expected one of {list(CAUSES)}")
        counts[cause] += 1
    return counts
