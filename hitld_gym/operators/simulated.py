"""A simulated operator: a surrogate study participant that drives any operator interface.

What the operator knows and what it does:

* **Where to go.** It follows the task's scripted expert for the plan: the expert
  (``make_expert(env.unwrapped)``) says where the hand must be next (``Waypoint.pos``, with its
  tolerance and speed), which orientation the hand needs there, and the gripper. The expert only
  plans; it never touches the env. Not recording a demonstration, it settles for the position
  and orientation the task tolerates where the task's expert says (its ``TASK_POS_TOL_M`` and
  ``TASK_ROT_TOL_DEG``, applied by ``demonstrating=False``), not the expert's tighter tolerances.
* **How to get there.** It acts only through the interface's axes and buttons. Every interface
  publishes its mapping (:meth:`~hitld_gym.wrappers.interfaces.OperatorInterface.motion_matrix`), so
  the operator picks, per mode, the stick deflections that best realise the motion it wants (least
  squares on the 6-D hand velocity), and picks the mode: it keeps working in the current mode while
  that mode still does at least ``STAY_SHARE`` of the wanted motion, then pays a mode-switch time
  (no input) and presses the mode button. Where the travelling mode moves the hand only along its
  pointing direction and turns that direction about the vertical (Point and Go), it steers as a
  driver parks: it aims so as to arrive facing the way the plan needs (a unicycle pose controller,
  forwards or backwards), and near the sub-goal it comes in along that heading, backing away and
  coming in again where a sideways error would need a steep approach. On other interfaces whose
  turning changes what the sticks do, it turns the way that makes the wanted translation reachable
  ("point, then go"). Orientation comes first, with the hand still,
  when the hand is turned far from what the plan needs (``TURN_FIRST_DEG``, once within
  ``TURN_FIRST_M`` of the sub-goal); otherwise it is fine-tuned near the sub-goal (``NEAR_M``), as
  people fix orientation at the object. Where the travelling mode turns the hand about one axis
  (Point and Go's sweep: the vertical), it sees the error as the yaw about that axis and the tilt
  left over (twist and swing) and turns each about its own axis, as a person levels a hand
  whichever way it points.
* **When the hand is not its own to turn** (HITL-D, oracle, none: ``interface.turns_hand()`` is
  False) it drives translation and the gripper only, and waits for the orientation to settle before
  grasping or releasing: the expert's ``owns_orientation=False`` mode.
* **Pacing.** At every new sub-goal of the plan it stops to look and decide (``pace_s``, no input),
  whatever the method, except the one right after closing or opening the gripper: lifting what it
  has just grasped, or backing out of what it has just let go, is anticipated by the grasp or the
  release (the Keystroke-Level Model's rule that an operator fully anticipated by the one before it
  gets no mental preparation of its own; docs/sources.md). So it does not hold a grasped piece on
  the table while it thinks. Arriving at a new sub-goal it also drops what it still meant to do
  for the old one (a mode switch not yet pressed, an axis choice, the rest of a look): its reason
  has gone, so a switch decided just before a grasp does not run on with the piece in the pads.
  A look thus ends where the plan moves on by itself: at a grasp the gripper is pressed on arrival
  and the look lasts until the grasp has settled (the waypoint's ``dwell_s``).
* **A position-controlled mode** (Point and Go's rotation mode: a deflection sets an offset from
  the home pose, letting go undoes it): it holds the stick where the offset it wants is, moving it
  there no faster than turns the hand at its preferred speed; it keeps its hand on the stick while
  it stops to look, decide or switch out of the mode, so the tilt stays; a turn beyond the largest
  offset is made in steps, leaving and re-entering the mode (``_point_stick``).
* **Choosing a rotation.** Each time it enters a mode that only turns the hand it first decides
  which axes to turn about and which way: ``decide_s`` per axis the needed rotation involves (in
  that mode's own axes: Cartesian's base roll/pitch/yaw, Point and Go's hand-aligned frame). With
  probability ``p_wrong`` per involved axis (``ROLL_FACTOR`` times that for an axis about base x,
  Cartesian's roll, the axis the paper's users struggled with) its first choice is wrong: it
  deflects the wrong axis or sign for ``NOTICE_S`` after its reaction time, notices, and decides
  again.
* **Joint limits.** It watches the wrist: a turn that would bring a joint within
  ``LIMIT_MARGIN_RAD`` of its limit (first order, through the Jacobian) is not taken, so it takes
  the other way round (to the planned heading, the long way; to face the sub-goal, driving
  backwards instead of forwards or the reverse). When a joint does reach its limit and the stick
  keeps driving it into the limit (``HIT_S``), it stops for its ``recover_s`` and unwinds: it
  deflects, for ``UNWIND_S``, the axis of the current mode that turns that joint away from its
  limit fastest (an axis that only turns the hand, where the mode has one).
* **Seeing the grasp.** Where the method cannot correct a tilted grasp (the hand is not its own to
  turn), it watches the held object from the moment the hand has lifted it ``LOOK_LIFT_M`` until
  it lets go; once it sits tilted more than ``REGRASP_TILT_DEG``
  (:meth:`~hitld_gym.experts.ScriptedExpert.held_tilt_deg`), at the lift or later on the way (a
  piece that pivots in the pads while the hand turns), it asks at once for a reset to grasp again
  (``regrasps``; ``give_up_reason`` ``"tilted_grasp"``): the tasks count a lifted object put back
  down as a failure, so a regrasp is a reset, taken before carrying the object on to a goal it
  cannot be fitted to.
* **Seeing the outcome.** At the end of the plan it looks once more (``pace_s``); the trial still
  going on then means the task is not done (the piece lies on the plate instead of in the box), and
  it asks at once for a reset (``give_up_reason`` ``"missed"``) instead of waiting out its patience
  with nothing left to do.
* **Learning from failures.** :meth:`learn` records what caused a failed attempt in
  :attr:`lessons`, which a later attempt or trial starts with (the study passes them on). With the
  hand not its own to turn, a novice grasps as soon as the hand is in place; after a failure or a
  regrasp (lesson ``"wait_orientation"``) it waits at pick-up until the orientation has settled for
  ``WAIT_S``, as the paper's HITL-D users learned to after their first Shape Match trial. Turning
  the hand itself, it makes a far turn (``TURN_FIRST_DEG``) on the way to a sub-goal; once it has
  run out of patience with the arm standing straight (``give_up_reason`` ``"arm_straight"``, see
  :meth:`_singularity`), it waits with that turn until the hand is within ``NEAR_M`` of the
  sub-goal's height (lesson ``"turn_low"``). Stuck at the wrist's singularity instead
  (``"wrist_singular"``) it learns nothing: no behaviour of its own put the wrist there.
* **Human limits**, each participant's own (:class:`OperatorParams`, drawn by
  :func:`draw_participants`): a reaction delay (what it decides reaches the stick ``reaction_s``
  later; it compensates with an internal forward model of the commands still in flight), lag (with
  probability ``p_lag`` per tick it keeps the previous deflection), noise (with probability ``eps``
  a fresh decision is a random stick direction), a stick deadband (deflections below it register as
  zero, so it pushes at least that far when it wants to move), a speed preference (largest
  deflection it uses), a mode-switch time that shrinks with practice, and patience: with no progress
  through the plan for ``patience_s`` it asks for a reset, like a participant lost in a
  configuration they cannot recover from.

The surrogate-pilot noise and lag follow the shared-autonomy benchmarks listed in docs/sources.md (Reddy
et al. RSS 2018; Yoneda et al. RSS 2023); the timing constants follow the Keystroke-Level Model
numbers there. See :data:`PARAM_RANGES` for every distribution and where it comes from. Two
population-level centres, ``pace_s`` and ``decide_s``, are fitted to one method's times in the
paper's Table I (:data:`CALIBRATION`, written by ``benchmarks/calibrate_study.py``).
"""

from __future__ import annotations

import json
import os
from collections import deque
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from hitld_gym.experts import ScriptedExpert, Waypoint, make_expert
from hitld_gym.wrappers.interfaces import OperatorInterface, find_interface

__all__ = [
    "CALIBRATION",
    "CALIBRATION_PATH",
    "PARAM_RANGES",
    "PRIOR_CENTRES",
    "OperatorParams",
    "SimulatedOperator",
    "check_overrides",
    "draw_participants",
]

#: The population-level centres fitted on one method of the paper's Table I (see
#: ``benchmarks/calibrate_study.py``; docs/study.md, "Calibration"): ``pace_s`` and ``decide_s``.
#: The environment variable ``HITLD_CALIBRATION`` names another file (the fit uses it to try
#: candidate centres in a study's worker processes).
CALIBRATION_PATH = Path(os.environ.get("HITLD_CALIBRATION") or Path(__file__).with_name("calibration.json"))
#: The base frame's vertical, about which Point and Go's sweep turns the hand.
_UP = np.array([0.0, 0.0, 1.0])
#: Prior centres, used where no calibration file exists: one KLM mental-preparation operator
#: (1.35 s; Card, Moran and Newell 1980) for each look-and-decide and for each axis decision.
PRIOR_CENTRES = {"pace_s": 1.35, "decide_s": 1.35}


def _load_calibration() -> dict[str, Any]:
    if not CALIBRATION_PATH.is_file():
        return {"centres": dict(PRIOR_CENTRES), "source": "prior (no calibration.json)"}
    data = json.loads(CALIBRATION_PATH.read_text(encoding="utf-8"))
    missing = set(PRIOR_CENTRES) - set(data.get("centres", {}))
    if missing:
        raise ValueError(f"{CALIBRATION_PATH} lacks centres for {sorted(missing)}")
    return data


#: The calibration in use: ``centres`` (pace_s, decide_s) and how they were fitted.
CALIBRATION: dict[str, Any] = _load_calibration()
#: A calibrated parameter is drawn from (1 - w, 1 + w) times its centre.
CALIBRATED_SPREAD = 0.5


def _around(centre: float) -> tuple[float, float]:
    return (centre * (1.0 - CALIBRATED_SPREAD), centre * (1.0 + CALIBRATED_SPREAD))


#: Each parameter of a participant is drawn uniformly from (low, high). Sources (docs/sources.md,
#: "Simulated operators"), and the assumptions where no source gives a number:
PARAM_RANGES: dict[str, tuple[float, float]] = {
    # Simple reaction time, about 0.2-0.3 s.
    "reaction_s": (0.2, 0.3),
    # Mode switch of a novice: mental preparation (1.35 s, KLM) plus a button press (0.2-0.28 s),
    # "roughly 0.3 s (practised) to 1.5 s (novice)". Participants had 60 s to familiarise, so each
    # starts between mid-range and novice; practice brings it towards PRACTISED_SWITCH_S.
    "switch_s": (0.8, 1.5),
    # Noisy pilot: a random action with probability eps. The benchmarks use 0.15-0.8 to degrade
    # pilots on purpose; able-bodied participants are taken at the low end of that range.
    "eps": (0.15, 0.3),
    # Laggy pilot: repeat the previous action with probability 0.8-0.85 (per 40 Hz tick here: the
    # deflection then changes about every 0.15-0.17 s, a human corrective-movement rate).
    "p_lag": (0.8, 0.85),
    # Assumption: a joystick deadband of 5-15 % of full deflection.
    "deadband": (0.05, 0.15),
    # Assumption: participants use 50-100 % of the stick's range.
    "speed": (0.5, 1.0),
    # Assumption: proportional approach, 2-4 /s (the scripted expert uses 5 /s): the hand slows
    # within speed * v_max / gain (2.5-10 cm) of a sub-goal, a minimum-jerk-like approach.
    "gain": (2.0, 4.0),
    # Assumption: rotational approach, 1.5-3 /s (the orientation channel's P gain is 2 /s).
    "rot_gain": (1.5, 3.0),
    # Assumption: a participant who makes no progress for 20-40 s asks for a reset.
    "patience_s": (20.0, 40.0),
    # Look-and-decide pause at each sub-goal, every method: prior centre one KLM mental operator
    # (1.35 s, Card, Moran and Newell 1980); the Point and Go paper counts such pauses (its PnG cut
    # them by 41 % against Cartesian). Centre fitted (CALIBRATION), spread +-50 %.
    "pace_s": _around(CALIBRATION["centres"]["pace_s"]),
    # Deciding one rotation axis and its sign on entering a rotation mode: prior centre one KLM
    # mental operator; mental rotation runs at about 60 deg/s (Shepard and Metzler 1971), so
    # mapping a 45-90 deg turn onto an axis costs about 1 s more per axis. Herlant, Holladay and
    # Srinivasa (HRI 2016) measured mode switching at about 17 % of execution time. Centre fitted
    # (CALIBRATION), spread +-50 %.
    "decide_s": _around(CALIBRATION["centres"]["decide_s"]),
    # Assumption (no study gives a number): a wrong first axis or sign per involved axis 10-25 %
    # of the time (roll: ROLL_FACTOR times that), from the paper's "users commonly struggled with
    # the roll".
    "p_wrong": (0.1, 0.25),
    # Assumption: a participant who runs a joint into its limit stops 3-6 s to work out how to get
    # out (the paper: Point and Go users were visibly frustrated where the forearm joints flipped).
    "recover_s": (3.0, 6.0),
}
#: Mode-switch time (s) of a practised user (Keystroke-Level Model, docs/sources.md: about 0.3 s).
PRACTISED_SWITCH_S = 0.3
#: Trials with an interface after which half of the novice's extra switch time is gone (assumption).
PRACTICE_HALF_LIFE = 3.0


@dataclass(frozen=True)
class OperatorParams:
    """One participant. Defaults are the middle of :data:`PARAM_RANGES`.

    Attributes:
        reaction_s: delay (s) from a decision to the stick.
        switch_s: time (s) a mode switch costs a novice (no input meanwhile).
        eps: probability that a fresh decision is a random stick direction (of the intended size).
        p_lag: probability per control tick of keeping the previous deflection.
        deadband: stick deflections below this register as zero.
        speed: largest deflection the participant uses (speed preference).
        gain: 1/s, translation approach: wanted speed = gain × distance, capped by ``speed``.
        rot_gain: 1/s, the same for rotation.
        patience_s: no progress through the plan for this long and the participant asks for a reset.
        pace_s: look-and-decide pause (s) at every new sub-goal.
        decide_s: time (s) to choose one rotation axis and its sign on entering a rotation mode.
        p_wrong: probability, per axis involved, that the first choice of axis or sign is wrong.
        recover_s: pause (s) after running a joint into its limit, before unwinding.
    """

    reaction_s: float = 0.25
    switch_s: float = 1.15
    eps: float = 0.225
    p_lag: float = 0.825
    deadband: float = 0.1
    speed: float = 0.75
    gain: float = 3.0
    rot_gain: float = 2.25
    patience_s: float = 30.0
    pace_s: float = CALIBRATION["centres"]["pace_s"]
    decide_s: float = CALIBRATION["centres"]["decide_s"]
    p_wrong: float = 0.175
    recover_s: float = 4.5

    def __post_init__(self) -> None:
        for name in ("eps", "p_lag", "deadband", "p_wrong"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {value}")
        if not 0.0 < self.speed <= 1.0:
            raise ValueError(f"speed must be in (0, 1], got {self.speed}")
        for name in ("reaction_s", "switch_s", "pace_s", "decide_s", "recover_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("gain", "rot_gain", "patience_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def check_overrides(fixed: dict[str, float]) -> None:
    """ValueError naming the first entry of ``fixed`` that is not an ``OperatorParams`` field or
    not a valid value for it."""
    names = [f.name for f in fields(OperatorParams)]
    unknown = [k for k in fixed if k not in names]
    if unknown:
        raise ValueError(f"unknown operator parameter(s) {unknown}; known: {', '.join(names)}")
    OperatorParams(**fixed)


def draw_participants(n: int, seed: int = 0, fixed: dict[str, float] | None = None) -> list[OperatorParams]:
    """``n`` participants, each parameter drawn uniformly from :data:`PARAM_RANGES`; same seed, same
    people. ``fixed`` gives every participant these values instead of their draws (the other
    parameters are drawn as without it)."""
    if n < 1:
        raise ValueError(f"need at least one participant, got {n}")
    fixed = dict(fixed or {})
    check_overrides(fixed)
    rng = np.random.default_rng(seed)
    names = [f.name for f in fields(OperatorParams)]
    people = []
    for _ in range(n):
        drawn = {k: float(rng.uniform(*PARAM_RANGES[k])) for k in names}
        people.append(OperatorParams(**{**drawn, **fixed}))
    return people


@dataclass
class _Pending:
    """A decision on its way to the stick, with the hand motion it will cause (forward model)."""

    action: np.ndarray
    linear: np.ndarray
    angular: np.ndarray


class SimulatedOperator:
    """Drives an ``OperatorInterface`` (the outermost one in ``env``'s chain) through a task.

    Call :meth:`reset` after every ``env.reset``, then ``env.step(operator.act())`` each tick.
    :attr:`wants_reset` turns True when the participant has given up on the current attempt; call
    :meth:`learn` with the reason before resetting, so that the next attempt does better.

    Args:
        env: the method env (e.g. from ``make_method_env``).
        params: the participant.
        seed: seed of the participant's noise for this trial.
        practice: earlier trials of this participant with a mode-switching interface (the study
            counts Point and Go and Cartesian together); shortens mode switches.
        lessons: what earlier trials taught the participant (see :meth:`learn`).

    Counters of the current trial (all attempts): ``paces`` (look-and-decide pauses begun),
    ``decisions`` (entries into a rotation mode that needed a choice of axes), ``decide_units``
    (``decide_s`` pauses scripted: one per involved axis, one more after each wrong first choice),
    ``wrong_choices``, ``limit_hits``, ``regrasps``. A look or decision dropped at a new sub-goal
    (see "Pacing") is still counted.
    """

    #: The mode in use keeps being used while it realises at least this share of the wanted motion.
    STAY_SHARE = 0.2
    #: Aim inside the waypoint's tolerances by this factor.
    TOL_FRACTION = 0.6
    #: Work on orientation only within this distance (m) of the waypoint (or once there).
    NEAR_M = 0.05
    #: Turn the hand first, before travelling, when it is this far (degrees) from the plan's orientation.
    TURN_FIRST_DEG = 30.0
    #: ... once within this distance (m) of the waypoint (with the lesson ``"turn_low"``, and within
    #: ``NEAR_M`` of its height) ...
    TURN_FIRST_M = 0.15
    #: ... and keep turning until within this (degrees).
    TURN_DONE_DEG = 8.0
    #: In a position-controlled mode the hand has got to where the stick sends it within this (degrees).
    TRACKED_DEG = 1.0
    #: At the waypoint, the largest turn made for a correction, as a fraction of 90 degrees.
    NEAR_TURN = 0.5
    #: Steering gain (deflection per rad of turn still to go, at full wanted speed).
    STEER_GAIN = 2.0
    #: A mode axis is involved in a rotation when it carries this share of the largest deflection.
    INVOLVED_SHARE = 0.25
    #: A wrong first choice of a roll axis (about base x) is this many times as likely.
    ROLL_FACTOR = 2.0
    #: How long (s), after the reaction time, a wrong axis or sign runs before it is noticed.
    NOTICE_S = 0.5
    #: An imagined turn must leave every joint this far (rad, about 15 degrees) from its limit.
    LIMIT_MARGIN_RAD = 0.26
    #: A joint this close (rad) to its limit counts as at the limit (the controller stops at 0.05).
    AT_LIMIT_RAD = 0.08
    #: Driving a joint at its limit further into it for this long (s) is a hit.
    HIT_S = 1.0
    #: How long (s) it deflects the unwinding axis after a hit.
    UNWIND_S = 1.5
    #: It watches the held object once the hand is this far (m) above where it closed the gripper.
    LOOK_LIFT_M = 0.02
    #: It regrasps an object held tilted more than this (degrees) when it cannot turn the hand
    #: (an assumption: the cross must go through its hole nearly level).
    REGRASP_TILT_DEG = 15.0
    #: With the lesson ``"wait_orientation"``: how long (s) the orientation must have settled at
    #: pick-up (the paper's "additional period").
    WAIT_S = 1.0
    _STEER_ANGLES = tuple(np.radians(np.concatenate([np.arange(5.0, 91.0, 5.0), -np.arange(5.0, 91.0, 5.0)])))
    #: Steering to a pose (an interface that moves the hand only along its pointing direction and
    #: turns it about the vertical): the angle gains of the polar-coordinates pose controller, as
    #: multiples of the participant's translation ``gain`` (Siegwart, Nourbakhsh and Scaramuzza,
    #: "Introduction to Autonomous Mobile Robots", 2nd ed., chapter 3, in docs/sources.md: k_rho = 3,
    #: k_alpha = 8, k_beta = -1.5; stable for k_rho > 0, k_beta < 0, k_alpha > k_rho).
    POSE_ALPHA = 8.0 / 3.0
    POSE_BETA = -0.5
    #: Within this (m, horizontal) of the sub-goal a sideways error is not steered out (that would
    #: turn the hand about 90 degrees for millimetres) ...
    POSE_NEAR_M = 0.05
    #: ... but backed away from along the planned heading, until the sub-goal is this many times
    #: the sideways error ahead, and approached again (as a driver backs up to park).
    POSE_BACK_RATIO = 3.0
    #: ... when the sideways error needs a steeper approach than this (degrees).
    POSE_STEEP_DEG = 30.0
    #: A sub-goal whose orientation tolerance is at least this (degrees) leaves the heading free:
    #: the participant only points at it and goes.
    FREE_HEADING_DEG = 90.0
    #: Drive backwards while the sub-goal lies more than this (degrees) behind the pointing
    #: direction's perpendicular; the hysteresis keeps the choice while near 90 degrees.
    POSE_REVERSE_HYST_DEG = 20.0

    def __init__(
        self,
        env,
        params: OperatorParams | None = None,
        seed: int = 0,
        practice: int = 0,
        lessons: frozenset[str] | set[str] = frozenset(),
    ) -> None:
        if practice < 0:
            raise ValueError(f"practice must be >= 0, got {practice}")
        self.interface: OperatorInterface = find_interface(env)
        self.params = params or OperatorParams()
        self.seed = seed
        self.practice = practice
        self.lessons: set[str] = set(lessons)
        self.owns_orientation = self.interface.turns_hand()
        extra = max(self.params.switch_s - PRACTISED_SWITCH_S, 0.0)
        self.switch_s = min(
            self.params.switch_s, PRACTISED_SWITCH_S + extra * 0.5 ** (practice / PRACTICE_HALF_LIFE)
        )
        self._rng = np.random.default_rng(seed)
        self.expert: ScriptedExpert | None = None
        self.paces = 0
        self.decisions = 0
        self.decide_units = 0
        self.wrong_choices = 0
        self.limit_hits = 0
        self.regrasps = 0

    # -- public API ----------------------------------------------------------------------
    def reset(self) -> None:
        """Start a new attempt (call after ``env.reset``)."""
        base = self.interface.unwrapped
        hz = base.control_hz
        self._hz = hz
        self._dt = base.control_dt
        self._v_max = base.max_linear_speed
        self._w_max = base.orientation.max_angular_speed
        self.expert = make_expert(base, owns_orientation=self.owns_orientation, demonstrating=False)
        self.expert.reset()
        self._mode = self.interface.modes.index(self.interface.mode)
        n_axes = len(self.interface.axes)
        self._n_axes = n_axes
        self._button = {name: n_axes + i for i, name in enumerate(self.interface.buttons)}
        self._gripper = -1.0
        idle = self._action(np.zeros(n_axes), mode_press=False)
        self._fifo: deque[_Pending] = deque(
            _Pending(idle.copy(), np.zeros(3), np.zeros(3)) for _ in range(round(self.params.reaction_s * hz))
        )
        self._axes = np.zeros(n_axes)
        # What it does next, one entry per tick, before deciding afresh: (deflection or None for
        # no input, press the mode button).
        self._script: deque[tuple[np.ndarray | None, bool]] = deque()
        self._switch_ticks_total = max(1, round(self.switch_s * hz))
        self._waypoint: Waypoint | None = None
        self._grip_waypoint: Waypoint | None = None
        self._progress_at = base.time_s
        self._distance = 0.0
        self._in_position = False
        self._careful = 1.0
        self._turning = False
        #: The rotation (rotation vector, base frame) the participant wants the hand to make now.
        self._turn = np.zeros(3)
        self._decided_s = base.time_s
        self._steering = self._steering_axes()
        self._reverse = False
        self._backing = False
        self._blocked_s = 0.0
        self._closed_z: float | None = None
        self._lifted = False
        self.wants_reset = False
        #: Why the participant asks for a reset (read with ``wants_reset``).
        self.give_up_reason = "lost"

    def learn(self, reason: str) -> None:
        """Take the lesson of a failed attempt (``reason``: the env's failure, or the participant's
        own :attr:`give_up_reason`: ``"lost"``, ``"arm_straight"``, ``"wrist_singular"``,
        ``"tilted_grasp"``, ``"missed"``).

        Where the hand is not its own to turn, any failure teaches it to wait for the orientation
        at pick-up (``"wait_orientation"``): the one behaviour the participant controls that leaves
        the assistance too little time. Where it turns the hand itself, getting stuck with the arm
        standing straight teaches it to make a far turn on the way only once the hand is down at
        the sub-goal's height (``"turn_low"``): turning a level hand to point down, high above the
        object, lifts the wrist by the hand's length until the arm stands straight.
        """
        if not self.owns_orientation:
            self.lessons.add("wait_orientation")
        elif reason == "arm_straight":
            self.lessons.add("turn_low")

    def _singularity(self) -> str | None:
        """Which singularity the arm is at, as the participant sees it, or None.

        At a singularity the hand no longer goes the way the stick sends it: the Jacobian's smallest
        singular value is below the controller's ``singular_threshold``, where its damping trades
        the commanded direction for bounded joint speeds. ``"arm_straight"`` where the joint motion
        that does nothing there lies mostly in the joints that place the wrist (the elbow stretched
        out), else ``"wrist_singular"`` (the wrist's joints 4 and 6 in line: the forearm must flip).
        """
        base = self.interface.unwrapped
        _, sigma, vt = np.linalg.svd(base.robot.jacobian())
        if sigma[-1] >= base.controller.singular_threshold:
            return None
        placing = vt[-1, : base.robot.spec.wrist_placing_joints]
        return "arm_straight" if float(placing @ placing) > 0.5 else "wrist_singular"

    def act(self) -> np.ndarray:
        """The interface action for this tick (axes, then buttons)."""
        if self.expert is None:
            raise RuntimeError("call reset() after env.reset() before act()")
        base = self.interface.unwrapped
        self._pick_up_rule()
        self.expert.act()  # advances through the plan as the hand reaches its waypoints
        wp = self.expert.waypoint
        if wp is not self._waypoint:
            # The motion right after closing or opening the gripper (lifting, backing out) is
            # anticipated by it: no look of its own.
            continues = (
                wp is not None and self._waypoint is not None and self._waypoint is self._grip_waypoint
            )
            if wp is not None and self._waypoint is not None and wp.gripper != self._waypoint.gripper:
                self._grip_waypoint = wp
            self._waypoint = wp
            self._progress_at = base.time_s
            self._reverse = self._backing = False
            # What it had still to do for the old sub-goal (a mode switch not yet pressed, an axis
            # choice, the rest of a look) has lost its reason: it decides afresh for the new one.
            self._script.clear()
            # Look at the new sub-goal and decide how to go about it; at the end of the plan, look
            # at the outcome.
            if not continues:
                self.paces += 1
                self._wait(self.params.pace_s)
        self._look_at_grasp(wp)
        if wp is None and not self._script:
            # The plan is done and the trial goes on, so the task is not: the participant has seen
            # the piece lie on the plate (or the cube beside the target) and starts again at once,
            # instead of waiting out its patience.
            self.give_up_reason = "missed"
            self.wants_reset = True
        if not self.wants_reset and base.time_s - self._progress_at > self.params.patience_s:
            self.wants_reset = True
            self.give_up_reason = self._singularity() or "lost"
        pending = self._decide(wp)
        self._fifo.append(pending)
        return self._fifo.popleft().action.astype(np.float32)

    # -- behaviour ------------------------------------------------------------------------
    def _pick_up_rule(self) -> None:
        """How long it waits for the assistance's orientation before grasping (hand not its own)."""
        assert self.expert is not None
        if self.owns_orientation:
            return
        picking = self._gripper < 0
        if "wait_orientation" in self.lessons:
            self.expert.settle_s = self.WAIT_S if picking else ScriptedExpert.SETTLED_S
        else:
            self.expert.settle_s = 0.0 if picking else ScriptedExpert.SETTLED_S

    def _look_at_grasp(self, wp: Waypoint | None) -> None:
        """From the lift until the release, watch how the object sits in the hand; regrasp once it
        sits tilted beyond what the method can correct."""
        assert self.expert is not None
        if wp is None or wp.gripper <= 0:
            self._closed_z, self._lifted = None, False
            return
        if self.owns_orientation or self.wants_reset:
            return
        z = float(self.interface.unwrapped.robot.tool_pose()[0][2])
        if self._closed_z is None:
            self._closed_z = z
        self._lifted = self._lifted or z >= self._closed_z + self.LOOK_LIFT_M
        tilt = self.expert.held_tilt_deg() if self._lifted else None
        if tilt is None or tilt <= self.REGRASP_TILT_DEG:
            return
        # Setting a lifted object down counts as a failure in these tasks (a piece put back on the
        # table is "dropped_off_box"), so the regrasp is a reset asked for at once, instead of
        # carrying the tilted object to the goal and failing there.
        self.regrasps += 1
        self.give_up_reason = "tilted_grasp"
        self.wants_reset = True

    def _pause(self, seconds: float) -> None:
        """No input for ``seconds`` (after whatever is already scripted)."""
        self._script.extend((None, False) for _ in range(round(seconds * self._hz)))

    def _wait(self, seconds: float) -> None:
        """Stop for ``seconds``: no input, except in a position-controlled mode, where letting go
        would undo the adjustment made, so the hand stays on the stick as it is."""
        if not self.interface.position_controlled(self.interface.modes[self._mode]):
            self._pause(seconds)
            return
        self._script.extend((self._axes.copy(), False) for _ in range(round(seconds * self._hz)))

    # -- decisions -----------------------------------------------------------------------
    def _action(self, axes: np.ndarray, mode_press: bool) -> np.ndarray:
        out = np.full(self._n_axes + len(self._button), -1.0)
        out[: self._n_axes] = axes
        if "mode" in self._button:
            out[self._button["mode"]] = 1.0 if mode_press else -1.0
        if "gripper" in self._button:
            out[self._button["gripper"]] = self._gripper
        return out

    def _pending(self, axes: np.ndarray, mode_press: bool = False) -> _Pending:
        mode = self.interface.modes[self._mode]
        motion = self.interface.motion_matrix(mode) @ axes
        if self.interface.position_controlled(mode):
            # The hand tracks where the stick is held: the participant reads the turn off the hand.
            motion[3:] = 0.0
        return _Pending(
            self._action(axes, mode_press),
            motion[:3] * self._v_max * self._dt,
            motion[3:] * self._w_max * self._dt,
        )

    def _decide(self, wp: Waypoint | None) -> _Pending:
        if wp is not None:
            self._gripper = float(wp.gripper)
        if self._script:  # pausing, switching mode, deciding, a wrong first choice, unwinding
            axes, press = self._script.popleft()
            self._progress_at += self._dt  # thinking is not being lost
            if press:
                self._mode = (self._mode + 1) % len(self.interface.modes)
            self._axes = np.zeros(self._n_axes) if axes is None else axes
            self._decided_s = self.interface.unwrapped.time_s
            return self._pending(self._axes, press)
        if self._limit_hit():
            return self._pending(self._axes)
        if self._rng.random() < self.params.p_lag:
            return self._pending(self._axes)
        wanted = self._wanted_motion(wp)
        axes = self._stick(wanted)
        position = self.interface.position_controlled(self.interface.modes[self._mode])
        if axes is not None and position:
            axes = self._point_stick()
        if axes is None:  # decided to switch mode
            self._plan_switch(wanted)
            return self._decide(wp)
        # A decision moves the stick from where it is held in a position-controlled mode, from rest
        # in a velocity mode; noise sends that move a random way.
        held = self._axes if position else np.zeros(self._n_axes)
        move = axes - held
        if self._rng.random() < self.params.eps:
            direction = self._rng.normal(size=self._n_axes)
            move = direction / max(float(np.linalg.norm(direction)), 1e-9) * float(np.linalg.norm(move))
        axes = np.clip(held + move, -1.0, 1.0)
        self._axes = axes if position else self._deadband(axes)
        self._decided_s = self.interface.unwrapped.time_s
        return self._pending(self._axes)

    def _point_stick(self) -> np.ndarray | None:
        """In a position-controlled mode: where to hold the stick so that the hand turns as wanted
        (the offset from the home pose that the turn needs), or None to leave the mode.

        The stick is moved there no faster than turns the hand at the participant's preferred speed
        (``speed`` times the max angular speed, since the last decision), as it would turn it in a
        velocity mode. A turn beyond the mode's largest offset is made in steps: the stick at full
        deflection towards it until the hand has got there (``TRACKED_DEG``), then out of the
        mode, keeping that orientation, and in again for the rest. The deadband push does not
        apply: a deflection here is a pose, and the device rescales past its dead zone.
        """
        interface = self.interface
        mode = interface.modes[self._mode]
        now = Rotation.from_quat(interface.unwrapped.robot.tool_pose()[1])
        home = interface.home if interface.home is not None and interface.mode == mode else now
        desired = Rotation.from_rotvec(self._turn) * now
        offset = (desired * home.inv()).as_rotvec()
        axes, _ = _least_squares(interface.motion_matrix(mode)[3:] * interface.max_offset_rad, offset)
        peak = float(np.max(np.abs(axes)))
        saturated = peak > 1.0
        if saturated:
            axes = axes / peak
        elapsed = max(interface.unwrapped.time_s - self._decided_s, self._dt)
        reach = self.params.speed * self._w_max * elapsed / interface.max_offset_rad
        moved = self._axes + _cap(axes - self._axes, reach)
        if not saturated or interface.home is None or interface.mode != mode or not np.allclose(moved, axes):
            return moved
        reached = interface.offset_target(axes) * now.inv()
        return None if np.degrees(reached.magnitude()) < self.TRACKED_DEG else axes

    def _plan_switch(self, wanted: np.ndarray) -> None:
        """Script a mode switch (no input, then the press) and, into a mode that only turns the
        hand, the choice of axes and signs for ``wanted`` (and a wrong first choice, sometimes)."""
        self._wait(self._switch_ticks_total / self._hz - self._dt)
        self._script.append((None, True))
        modes = self.interface.modes
        target = modes[(self._mode + 1) % len(modes)]
        matrix = self.interface.motion_matrix(target)
        if np.any(matrix[:3]) or not np.any(matrix[3:]):
            return
        axes, _ = _least_squares(matrix, wanted)
        peak = float(np.max(np.abs(axes)))
        if peak == 0.0:
            return
        involved = np.flatnonzero(np.abs(axes) >= self.INVOLVED_SHARE * peak)
        p = self.params
        self.decisions += 1
        self.decide_units += len(involved)
        self._pause(p.decide_s * len(involved))
        for i in involved:
            roll = abs(float(matrix[3, i])) > 0.9 * float(np.linalg.norm(matrix[3:, i]))
            if self._rng.random() >= min(1.0, p.p_wrong * (self.ROLL_FACTOR if roll else 1.0)):
                continue
            self.wrong_choices += 1
            wrong = np.zeros(self._n_axes)
            others = [j for j in range(self._n_axes) if j != i and np.any(matrix[3:, j])]
            if others and self._rng.random() < 0.5:  # the wrong axis, else the wrong sign
                wrong[int(self._rng.choice(others))] = np.sign(axes[i]) * p.speed * 0.5
            else:
                wrong[i] = -np.sign(axes[i]) * p.speed * 0.5
            ticks = round((p.reaction_s + self.NOTICE_S) * self._hz)
            self._script.extend((wrong.copy(), False) for _ in range(ticks))
            self.decide_units += 1
            self._pause(p.decide_s)
            break

    def _limit_hit(self) -> bool:
        """Whether a joint has just been run into its limit; if so, script the recovery.

        A hit: a joint within ``AT_LIMIT_RAD`` of its limit that the stick has been driving
        further into it for ``HIT_S`` (the arm cannot follow that part of the command).
        """
        robot = self.interface.unwrapped.robot
        if not np.any(self._axes):
            self._blocked_s = 0.0
            return False
        q = robot.joint_positions()
        near = np.minimum(q - robot.lower, robot.upper - q)
        joint = int(np.argmin(near))
        if near[joint] > self.AT_LIMIT_RAD:
            self._blocked_s = 0.0
            return False
        commanded = self._commanded(self._axes)
        twist = np.concatenate([commanded[:3] * self._v_max, commanded[3:] * self._w_max])
        away = 1.0 if q[joint] - robot.lower[joint] < robot.upper[joint] - q[joint] else -1.0
        if float(np.linalg.pinv(robot.jacobian())[joint] @ twist) * away >= 0.0:
            self._blocked_s = 0.0
            return False
        self._blocked_s += self._dt
        if self._blocked_s < self.HIT_S:
            return False
        self._blocked_s = 0.0
        self.limit_hits += 1
        self._pause(self.params.recover_s)
        unwind = self._unwinding_axes(joint, away)
        if unwind is not None:
            self._script.extend((unwind.copy(), False) for _ in range(round(self.UNWIND_S * self._hz)))
        return True

    def _unwinding_axes(self, joint: int, away: float) -> np.ndarray | None:
        """The deflection of the current mode that turns ``joint`` in direction ``away`` fastest,
        among the axes that only turn the hand where the mode has any (a person unwinds a wrist by
        turning the hand back, not by driving it away)."""
        robot = self.interface.unwrapped.robot
        matrix = self.interface.motion_matrix(self.interface.modes[self._mode])
        jac_pinv = np.linalg.pinv(robot.jacobian())
        turning = [i for i in range(self._n_axes) if not np.any(matrix[:3, i]) and np.any(matrix[3:, i])]
        best, best_rate = None, 0.0
        for i in turning or range(self._n_axes):
            motion = self._commanded(np.eye(self._n_axes)[i])
            twist = np.concatenate([motion[:3] * self._v_max, motion[3:] * self._w_max])
            rate = float(jac_pinv[joint] @ twist) * away
            if abs(rate) > abs(best_rate):
                best, best_rate = i, rate
        if best is None or best_rate == 0.0:
            return None
        axes = np.zeros(self._n_axes)
        axes[best] = np.sign(best_rate) * self.params.speed
        return axes

    def _commanded(self, axes: np.ndarray) -> np.ndarray:
        """The hand motion ``axes`` asks for in the participant's mode (as ``motion_matrix``): in a
        position-controlled mode the interface is in, the turn towards the offset pose."""
        mode = self.interface.modes[self._mode]
        if self.interface.position_controlled(mode) and self.interface.mode == mode:
            return self.interface.hand_command(axes)
        return self.interface.motion_matrix(mode) @ axes

    def _predicted_pose(self) -> tuple[np.ndarray, Rotation]:
        """Where the hand will be once the commands in flight have acted (the internal model)."""
        robot = self.interface.unwrapped.robot
        pos, quat = robot.tool_pose()
        lin = sum((p.linear for p in self._fifo), np.zeros(3))
        ang = sum((p.angular for p in self._fifo), np.zeros(3))
        return pos + lin, Rotation.from_rotvec(ang) * Rotation.from_quat(quat)

    def _wanted_motion(self, wp: Waypoint | None) -> np.ndarray:
        """The 6-D hand velocity the participant wants (fractions of the max linear/angular speeds).

        Translation towards the waypoint. Orientation, when the participant owns it, in the order
        people use: first of all, with the hand held still, while the hand is turned far
        (> ``TURN_FIRST_DEG``, until within ``TURN_DONE_DEG``) from the orientation the plan needs
        (turn the hand the right way round before travelling); otherwise only near the waypoint
        (``NEAR_M``), to fine-tune it at the object. Turns the travelling mode (the interface's
        first) makes itself, such as Point and Go's sweep, are part of travelling: they do not
        count towards "far"; Point and Go's are steered all the way (:meth:`_steer_to_pose`), other
        interfaces' fine-tuned once the hand is in position.
        """
        wanted = np.zeros(6)
        self._distance = 0.0
        self._in_position = False
        self._turn = np.zeros(3)
        if wp is None:
            return wanted
        p = self.params
        pos, rot = self._predicted_pose()
        error = np.asarray(wp.pos, dtype=np.float64) - pos
        dist = float(np.linalg.norm(error))
        self._distance = dist
        self._in_position = in_position = dist <= wp.tol
        self._careful = wp.speed
        if dist > self.TOL_FRACTION * wp.tol:
            wanted[:3] = _cap(p.gain * error / self._v_max, p.speed * wp.speed)
        if not self.owns_orientation:
            return wanted
        assert self.expert is not None
        target = Rotation.from_euler("xyz", self.expert.orientation)
        rot_error = (target * rot.inv()).as_rotvec()
        aligned = np.linalg.norm(rot_error) <= self.TOL_FRACTION * np.radians(wp.rot_tol_deg)
        travel, other = self._split_rotation(rot_error)
        other_deg = float(np.degrees(np.linalg.norm(other)))
        if aligned:
            self._turning = False
        elif (
            other_deg > self.TURN_FIRST_DEG
            and dist < self.TURN_FIRST_M
            and ("turn_low" not in self.lessons or abs(error[2]) < self.NEAR_M)
        ):
            self._turning = True
        elif other_deg < self.TURN_DONE_DEG:
            self._turning = False
        if self._turning:
            wanted[:3] = 0.0
            turn = rot_error
        else:
            near = dist < max(self.NEAR_M, wp.tol) and not aligned
            turn = other if near else np.zeros(3)
            if self._steering is not None:
                self._turn = turn
                linear, yaw_rate = self._steer_to_pose(wp, pos, rot, target)
                wanted[:2] = linear[:2]
                omega = p.rot_gain * turn + yaw_rate
                if np.any(omega):
                    wanted[3:] = _cap(omega / self._w_max, p.speed)
                return wanted
            if in_position and not aligned:
                turn = turn + travel
        self._turn = turn
        if np.any(turn):
            wanted[3:] = _cap(p.rot_gain * turn / self._w_max, p.speed)
        return wanted

    def _steering_axes(self) -> tuple[int, int] | None:
        """(forward axis, sweep axis) where the travelling mode moves the hand horizontally only along
        one axis and turns it only about the vertical with another (Point and Go); else None."""
        if not self.owns_orientation:
            return None
        matrix = self.interface.motion_matrix(self.interface.modes[0])
        horizontal = [j for j in range(matrix.shape[1]) if np.linalg.norm(matrix[:2, j]) > 1e-9]
        turning = [j for j in range(matrix.shape[1]) if np.linalg.norm(matrix[3:, j]) > 1e-9]
        if len(horizontal) != 1 or len(turning) != 1 or horizontal == turning:
            return None
        if np.linalg.norm(matrix[3:5, turning[0]]) > 1e-9:  # turns about more than the vertical
            return None
        return horizontal[0], turning[0]

    def _heading(self, rot: Rotation) -> float:
        """Angle (rad, about the vertical) of the forward axis's motion with the hand at ``rot``."""
        assert self._steering is not None
        forward = self.interface.motion_matrix(self.interface.modes[0], rot.as_quat())[:2, self._steering[0]]
        return float(np.arctan2(forward[1], forward[0]))

    def _steer_to_pose(
        self, wp: Waypoint, pos: np.ndarray, rot: Rotation, target: Rotation
    ) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal velocity (fraction of the max linear speed) and yaw rate (rad/s, base frame)
        that bring the hand to the sub-goal's position with the plan's heading, on an interface that
        can only go along its pointing direction and turn it (Point and Go's translation mode).

        People do not point at a goal, go, and then turn on the spot: they aim so as to arrive
        already facing the right way, as a driver parks. Far from the sub-goal this is the
        polar-coordinates pose controller of a unicycle (``POSE_ALPHA``, ``POSE_BETA``), forwards or
        backwards, whichever faces the goal; in position, the heading is turned and what is left
        along the pointing direction driven out; within
        ``POSE_NEAR_M`` a sideways error that would need a steep approach is backed away from along the
        planned heading and approached again. A turn to the planned heading that would wind a joint
        into its limit (first order) goes the other way round.
        """
        p = self.params
        theta = self._heading(rot)
        delta = np.asarray(wp.pos, dtype=np.float64)[:2] - pos[:2]
        rho = float(np.linalg.norm(delta))
        free = wp.rot_tol_deg >= self.FREE_HEADING_DEG
        goal_heading = theta if free else theta + self._yaw_turn(_wrap(self._heading(target) - theta))
        limit = p.speed * wp.speed
        forward = np.array([np.cos(theta), np.sin(theta), 0.0])
        # Where the sub-goal asks for care (``wp.speed``) the hand is turned as carefully as moved.
        turn_to_heading = _cap(p.rot_gain * (goal_heading - theta) * _UP, limit * self._w_max)
        if rho <= wp.tol:  # in position: the heading, and what the pointing direction can still fix
            self._backing = False
            ahead = float(delta @ forward[:2]) if rho > self.TOL_FRACTION * wp.tol else 0.0
            return _cap(p.gain * ahead * forward / self._v_max, limit), turn_to_heading
        if rho < self.POSE_NEAR_M and not free:
            return self._park(delta, theta, goal_heading, limit, self.TOL_FRACTION * wp.tol)
        self._backing = False
        bearing = float(np.arctan2(delta[1], delta[0]))
        hysteresis = np.radians(self.POSE_REVERSE_HYST_DEG)
        off = abs(_wrap(bearing - theta))  # the sub-goal's bearing off the pointing direction
        reverse = off > np.pi / 2 - hysteresis if self._reverse else off > np.pi / 2 + hysteresis
        # Pointing the front (or the back) at the sub-goal turns the hand one way or the other; the
        # way that would wind the wrist into its limit is not taken.
        if self._winds_into_limit(_wrap(bearing - theta - (np.pi if reverse else 0.0))) and not (
            self._winds_into_limit(_wrap(bearing - theta - (0.0 if reverse else np.pi)))
        ):
            reverse = not reverse
        self._reverse = reverse
        sign = -1.0 if self._reverse else 1.0
        alpha = _wrap(bearing - theta - (np.pi if self._reverse else 0.0))
        beta = 0.0 if free else (goal_heading - theta) - alpha
        k_rho = p.gain
        speed = k_rho * rho * max(np.cos(alpha), 0.0)  # m/s
        rate = k_rho * (self.POSE_ALPHA * alpha + self.POSE_BETA * beta)  # rad/s
        # Both slowed by the same factor where either exceeds what the participant uses, so the
        # path keeps its shape (slowing only the turn would spiral round the sub-goal).
        scale = min(1.0, limit * self._v_max / max(speed, 1e-12), limit * self._w_max / max(abs(rate), 1e-12))
        return sign * scale * speed / self._v_max * forward, scale * rate * _UP

    def _park(
        self, delta: np.ndarray, theta: float, goal_heading: float, limit: float, aim: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Near the sub-goal (``POSE_NEAR_M``): come in along the planned heading's line, aiming at
        the sub-goal but never more than ``POSE_STEEP_DEG`` off the planned heading; where
        the sideways error needs a steeper approach, back away along the line until it does not
        (``POSE_BACK_RATIO``), as a driver parks. The velocity is along the pointing direction, the
        turn about the vertical (as :meth:`_steer_to_pose` returns them). A sideways error within
        ``aim`` (m) is left alone."""
        p = self.params
        line = np.array([np.cos(goal_heading), np.sin(goal_heading)])
        along = float(delta @ line)  # > 0: the sub-goal lies ahead along the line
        sideways = float(line[0] * delta[1] - line[1] * delta[0])  # > 0: to the line's left
        if abs(sideways) <= aim:  # already within what it aims for: straight in
            sideways = 0.0
        steep = np.radians(self.POSE_STEEP_DEG)
        if abs(sideways) > abs(along) * np.tan(steep):
            self._backing = True
        elif abs(along) >= self.POSE_BACK_RATIO * abs(sideways):
            self._backing = False
        sign = 1.0 if along >= 0.0 else -1.0  # forwards when the sub-goal is ahead on the line
        if self._backing:
            wanted_heading, sign = goal_heading, -sign
        else:
            offset = float(np.arctan2(sideways, abs(along)))  # towards the sub-goal itself
            wanted_heading = goal_heading + sign * float(np.clip(offset, -steep, steep))
        error = wanted_heading - theta
        turn = _cap(p.rot_gain * error * _UP, limit * self._w_max)
        forward = np.array([np.cos(theta), np.sin(theta), 0.0])
        if abs(error) > steep:  # turn first
            return np.zeros(3), turn
        distance = self.POSE_NEAR_M if self._backing else float(np.linalg.norm(delta))
        speed = min(p.gain * distance * np.cos(error) / self._v_max, (0.5 if self._backing else 1.0) * limit)
        return sign * speed * forward, turn

    def _yaw_turn(self, short: float) -> float:
        """The turn about the vertical (rad) to take for ``short`` (wrapped): the other way round
        when the short way would wind a joint to within ``LIMIT_MARGIN_RAD`` of its limit."""
        if self._winds_into_limit(short):
            other = short - np.sign(short) * 2.0 * np.pi
            if not self._winds_into_limit(other):
                return other
        return short

    def _winds_into_limit(self, yaw: float) -> bool:
        """Whether turning the hand by ``yaw`` (rad) about the vertical would bring a joint within
        ``LIMIT_MARGIN_RAD`` of its limit, or nearer one it is already within (first order)."""
        robot = self.interface.unwrapped.robot
        q = robot.joint_positions()
        after = q + np.linalg.pinv(robot.jacobian())[:, 5] * yaw
        inside = np.all(after <= robot.upper - self.LIMIT_MARGIN_RAD) and np.all(
            after >= robot.lower + self.LIMIT_MARGIN_RAD
        )
        return not (inside or _towards_safety(q, after, robot))

    def _split_rotation(self, rot_error: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``rot_error`` (a rotation vector, base frame) split into (the part the travelling mode,
        the interface's first, can turn; the rest).

        Where the travelling mode turns the hand about one axis (Point and Go's sweep: the
        vertical) the split is the twist about that axis and the swing left over (``error = twist *
        swing``), so the rest is the hand's true tilt, and turning about it reduces the tilt
        whatever the yaw error: splitting the rotation vector itself would overstate the tilt and
        turn its axis by half the yaw error (59 degrees with the yaw 118 degrees off), so that
        nudging it tilts the hand sideways. Otherwise the rotation vector is projected onto the
        axes the travelling mode turns about (none for Cartesian: all of it is the rest).
        """
        angular = self.interface.motion_matrix(self.interface.modes[0])[3:]
        if not np.any(angular):
            return np.zeros(3), rot_error
        basis, values, _ = np.linalg.svd(angular, full_matrices=False)
        basis = basis[:, values > 1e-9]
        if basis.shape[1] != 1:
            travel = basis @ (basis.T @ rot_error)
            return travel, rot_error - travel
        axis = basis[:, 0]
        error = Rotation.from_rotvec(rot_error)
        x, y, z, w = error.as_quat()
        along = float(np.dot([x, y, z], axis))
        if abs(along) < 1e-12 and abs(w) < 1e-12:  # a half turn about a perpendicular axis: no twist
            return np.zeros(3), rot_error
        twist = Rotation.from_quat([*(along * axis), w])
        return twist.as_rotvec(), (twist.inv() * error).as_rotvec()

    def _stick(self, wanted: np.ndarray) -> np.ndarray | None:
        """Deflections for the current mode, or None when the participant decides to switch mode."""
        if not np.any(wanted):
            return np.zeros(self._n_axes)
        modes = self.interface.modes
        plans = {m: self._plan(m, wanted) for m in modes}
        total = float(wanted @ wanted)
        share = {m: (total - res) / total for m, (_, res) in plans.items()}
        current = modes[self._mode]
        best = max(modes, key=lambda m: share[m])
        if share[current] < self.STAY_SHARE and share[best] > share[current] + 0.1:
            return None
        axes = plans[current][0]
        peak = float(np.max(np.abs(axes)))
        return axes / peak if peak > 1.0 else axes

    def _plan(self, mode: str, wanted: np.ndarray) -> tuple[np.ndarray, float]:
        """Deflections in ``mode`` for ``wanted`` and the squared part of it the mode cannot do.

        Least squares on the mode's motion matrix. On an interface whose turning changes what the
        sticks do, other than the forward-and-sweep kind :meth:`_steer_to_pose` steers (Point and
        Go), it also steers on an axis that turns the hand where turning makes the wanted
        translation reachable: the participant imagines the hand turned by each of
        ``_STEER_ANGLES`` (up to 90 degrees either way, so it may point the hand away from the goal
        and reverse) and turns towards the best.
        If the goal lies far off the directions the sticks move the hand in (more than half of the
        wanted translation out of reach), it points first, turning at ``STEER_GAIN`` per rad still
        to go; otherwise it goes and corrects the pointing on the way, more gently the nearer the
        goal. The mode counts as able to do what it could do once pointed.
        """
        matrix = self.interface.motion_matrix(mode)
        axes, res = _least_squares(matrix, wanted)
        lin = wanted[:3]
        size = float(np.linalg.norm(lin))
        if size == 0.0 or self._in_position or self._steering is not None or not np.any(matrix[:3]):
            return axes, res
        now = _residual(matrix[:3], lin)
        if now < 0.05 * size**2:
            return axes, res
        turn = self._best_turn(mode, matrix, lin, now)
        if turn is None:
            return axes, res
        i, angle, after = turn
        limit = self.params.speed * self._careful
        steer = float(np.clip(self.STEER_GAIN * angle, -limit, limit))
        if now > 0.5 * size**2:
            axes[i] = steer
        else:
            axes[i] += steer * size / self.params.speed
        return axes, max(res - now + after, 0.0)

    def _best_turn(
        self, mode: str, matrix: np.ndarray, lin: np.ndarray, now: float
    ) -> tuple[int, float, float] | None:
        """(axis, deflection-signed angle, residual after) of the best imagined turn, or None."""
        rot = self._predicted_pose()[1]
        # Near the waypoint people turn less far for a small correction (they tack instead).
        max_turn = np.radians(90.0) * min(1.0, max(self.NEAR_TURN, self._distance / self.NEAR_M))
        best: tuple[int, float, float] | None = None
        robot = self.interface.unwrapped.robot
        q = robot.joint_positions()
        jac_pinv = np.linalg.pinv(robot.jacobian())
        for i in range(self._n_axes):
            axis = matrix[3:, i]
            norm = float(np.linalg.norm(axis))
            if norm < 1e-9:
                continue
            # Joint motion per rad of this turn (first order): turns that would wind a joint to
            # within LIMIT_MARGIN_RAD of its limit are not taken; the other way round may be.
            per_rad = jac_pinv[:, 3:] @ (axis / norm)
            for angle in self._STEER_ANGLES:
                if abs(angle) > max_turn + 1e-9:
                    continue
                after = q + per_rad * angle
                if np.any(after > robot.upper - self.LIMIT_MARGIN_RAD) or np.any(
                    after < robot.lower + self.LIMIT_MARGIN_RAD
                ):
                    if np.any(np.abs(after - q) > 1e-6) and not _towards_safety(q, after, robot):
                        continue
                turned = Rotation.from_rotvec(axis / norm * angle) * rot
                res = _residual(self.interface.motion_matrix(mode, turned.as_quat())[:3], lin)
                if res < 0.9 * now and (best is None or res < best[2] - 1e-9):
                    best = (i, angle / norm, res)
        return best

    def _deadband(self, axes: np.ndarray) -> np.ndarray:
        """Push past the stick's deadband on the axes that matter; the device zeroes the rest."""
        db = self.params.deadband
        peak = float(np.max(np.abs(axes))) if axes.size else 0.0
        out = axes.copy()
        small = np.abs(out) < db
        matters = np.abs(out) >= 0.3 * peak
        out[small & matters & (peak > 0)] = np.sign(out[small & matters & (peak > 0)]) * db
        out[np.abs(out) < db] = 0.0
        return out


def _towards_safety(q: np.ndarray, after: np.ndarray, robot: Any) -> bool:
    """Whether ``after`` is no nearer any limit than ``q`` for the joints already near one."""
    margin_now = np.minimum(q - robot.lower, robot.upper - q)
    margin_after = np.minimum(after - robot.lower, robot.upper - after)
    return bool(np.all(margin_after >= margin_now - 1e-9))


def _wrap(angle: float) -> float:
    """``angle`` (rad) in [-pi, pi)."""
    return float((angle + np.pi) % (2.0 * np.pi) - np.pi)


def _cap(vec: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(vec))
    return vec * (limit / norm) if norm > limit else vec


def _least_squares(matrix: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, float]:
    """Deflections that best realise ``wanted`` and the squared residual."""
    axes, *_ = np.linalg.lstsq(matrix, wanted, rcond=1e-6)
    return axes, float(np.sum((matrix @ axes - wanted) ** 2))


def _residual(matrix: np.ndarray, wanted: np.ndarray) -> float:
    return _least_squares(matrix, wanted)[1]
