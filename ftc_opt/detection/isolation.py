"""Fault detection and isolation from the momentum residual: which joint, which mode, since when.

Per joint j the isolator reads the observer's residual r_j (≈ the unexplained torque τ_f,j low-
passed at K_O) and decides a :class:`JointMode`. The decisions become the ``actuation`` the
controllers take (:class:`~ftc_opt.model.selection.JointSelection` with ``locked`` and ``scale``).

Detection. The residual is first low-passed once more, r̄ = r through a first-order filter of
time constant ``residual_time`` (sensor noise enters r unfiltered, as K_O A q̇̃, and this takes
most of it out), then e_j = r̄_j − b_j, where the baseline b_j follows r̄_j slowly (time constant
``baseline_time``) while the joint is healthy and quiet: it absorbs the slowly varying residual
of model error (masses, friction) but not a failure, which is a step. A fault is detected when

    |e_j| > θ_j = θ₀ + c_τ τ_max,j + c_r |τ̂_j| + c_v |q̇_j|

for ``confirm_ticks`` consecutive ticks (τ̂ the observer's filtered command, N m; q̇ in rad/s):
an absolute part for friction and sensor noise, a part relative to the command for inertia and
mass errors, a part for damping errors. The first ``warmup_ticks`` ticks of an episode, while the
velocity estimate and the residual settle, decide nothing.

Isolation. An actuator that delivers s τ of its command τ gives τ_f = (s − 1) τ, so after the
onset k₀ of the excursion (the first tick of the run of |e_j| > ``onset_fraction`` θ_j that led
to the detection) e_j,k = (s − 1) φ_j,k with φ the command filtered by the observer's recursion
and the residual filter, restarted at k₀; least squares over k ≥ k₀ gives ŝ, with the joint's
own viscous and Coulomb friction as two more, ridge-regularised, unknowns (a free joint's
back-driven gearbox resists its motion, which alone would look like a fraction of the torque
still acting). The joint is announced free-swinging at once (a safe guess: no torque
is asked of it) and then resolved:

* **locked** when its measured position drifts by less than ``lock_span`` rad over the last
  ``lock_ticks`` ticks, all after the onset (the drift: the mean of the newest three samples
  against the mean of the oldest three, which averages encoder noise; a brake stops the joint
  within a physics step, a free or degraded joint under an unbalanced torque moves);
  the onset is found to a few ticks, and one found before the brake engaged puts the joint's
  last motion into the window: a joint that has stopped (its newest three samples, and the
  last encoder difference, still) but was still for only part of the window (a sample of it
  ``lock_span`` or more from the newest three's mean) is waited for, up to ``lock_wait`` ticks
  more, until the window holds only its stillness; and, with the observer and
  ``held_fraction`` > 0, only if
  something held it there: the torque λ̂ the observer sees holding it over the window exceeds
  ``held_fraction`` θ₀ (a locked joint's actuator applies nothing, so e = λ ψ − φ with ψ a
  unit step and φ the commands since the onset through the residual's chain, while a free
  joint that nothing pulls, at a posture where gravity and the coupling balance, gives
  e = −φ: :func:`~.evidence.observed_hold`); a still joint that nothing held is resolved by ŝ below
  (off by default: docs/detection.md);
* as soon as it is seen moving after the onset (a drift of more than ``move_span`` rad over
  those ticks, or a last encoder difference faster than ``move_speed`` rad/s; a joint that has
  stopped since is waited for as above), or after ``lock_ticks`` ticks (and the wait) if it is
  not locked: **free** when ŝ < ``free_scale``, **degraded**
  with scale ŝ when ŝ ≤ ``healthy_scale`` (ŝ keeps being refined, and the announced scale
  follows it in steps of ``scale_step``), and **healthy** again (a false detection, reported
  as such) above; with ``absorb_false_detections`` (off by default) the residual it saw becomes
  the baseline (a lasting model error, which the baseline follows only while it is quiet, is
  otherwise detected again at once, and again), and with ``false_detection_hold`` > 0 (off by
  default) the joint's threshold θ_j is multiplied by ``false_detection_factor`` for that long
  (s): a residual that moves by about θ without a fault is not detected again every few ticks
  (the raised θ also widens the band in which the baseline follows the residual, and the onset
  scan's cut-off); with ``false_detection_probation`` > 0 (off by default) ticks the residual is
  absorbed as above (not with torque sensing, whose filter restarts from the newest mismatch
  instead) and the joint is on probation that long, as after a recovery (below): a fresh fit of
  the commands given since the false detection announces it free or degraded as soon as they
  excite it and ŝ says so, without a new detection (the absorbed residual may still be moving
  through the observer's and the filter's lags, and the fit then reads the rest of that motion
  as a fraction of the commands: a model error that ends just after it can be announced as a
  degraded actuator without crossing the threshold again);
* with torque sensors and ``unheld_ticks`` > 0, a still joint whose sensor reads no held torque
  over the ticks since the onset is announced **free** already after ``unheld_ticks`` ticks if
  ŝ < ``free_scale`` (nothing holds it, so no brake does; any other ŝ waits for the lock
  window), and resolved as a pending joint is once the lock window has passed: still and now
  reading a held torque it is **locked** (a brake holding very little is told from noise only
  by the longer mean), otherwise ŝ decides.

Onset. The excursion is the run of ticks back from the detection with |e| above
``onset_fraction`` θ (or as far back as the history goes). Every candidate onset k₀ from as many
ticks again before the excursion to the middle of its first half is scored by the least-squares
error of e = (s − 1) φ + friction with the regressors restarted at k₀, over the whole scanned
window (e itself before k₀, where the regressors are zero); the best k₀ is kept: the fault began
where the model fits. All candidates are fitted at once from the chain's impulse response (a few
small matrix products, a bounded cost), and the kept fit's chains are set to the state they reach
from k₀ (again from the impulse response), so that it continues tick by tick.

Recovery. A joint announced free or locked is *probed*: the controller's command there (zero) is
replaced by a square wave of amplitude ``probe_fraction`` τ_max,j and period ``probe_period``, which
a failed actuator does not deliver, so it costs nothing while the joint is failed. Its response,
fitted as above with forgetting over ``recovery_time``, gives ŝ ≈ 0 while failed and ≈ 1 once the
actuator is back: healthy again after ``recovery_ticks`` ticks in a row with ŝ > ``recovery_scale``.
A locked joint that moves again (released brake) is healthy again at once. With
``restart_on_recovery``, a joint announced healthy again after a failure has its residual restarted
at its baseline, the isolator's filter and the observer's own recursion alike
(:meth:`~.observer.MomentumObserver.restart`, which the :class:`~.controller.ObservedController`
calls for :attr:`FaultIsolator.restarts`): the torque the brake held, or the failed actuator did not
deliver, would otherwise decay through the observer's lag (1/K_O) and be detected again as a new
fault. With ``recovery_probation`` > 0 (off by default) ticks the restart is made and the joint is
on probation that long: a fit of the commands given since (:class:`~.fit.RecoveryWatch`), which act
if the actuator is back, announces it free or degraded as soon as they excite it and ŝ says so,
without a new detection, and ends when ŝ > ``healthy_scale``.

Torque sensors. With joint torque sensors, the isolator reads the mismatch m = τ̃ − τ between the
measured torque and the command of the period that just ended instead of the residual: (s − 1) τ
with no lag and no model error, for healthy, degraded and free joints alike (a locked joint's
brake torque shows in it too); the same tests run on it with thresholds set by the sensor noise
(:data:`TORQUE_SENSOR_ISOLATION`), and two use what only the sensor tells. A still joint is
locked only if the sensor reads a held torque there: the mean reading τ̃ = m + τ over the n
ticks of the window above θ₀/√n, three standard errors of the mean of a noise of θ₀/3 per
reading (θ₀ is set at about three times the sensor noise), so that a free joint that its
gearbox's friction or its posture keeps still, which reads noise only, is not taken for locked,
and a brake is, however little it holds, once that is above the noise of the mean. The held
torque is what the joint's own actuator does not explain: when the command varies over the
window (the probe's square wave on a pending joint), the readings are fitted as τ̃ = a τ + c and
the held torque is ĉ, judged against its own standard error, three times (θ₀/3) √(1/n + τ̄²/S)
with S = Σ (τ − τ̄)²; a degraded actuator that friction keeps still reads a τ (a the scale,
c = 0) and a brake reads c whatever is commanded (a locked joint's actuator applies nothing).
With a command too steady for the fit (that error above twice the mean's), or readings the line
does not fit to within twice their noise (the impulse of a brake stopping the joint, a held
torque that changed within the window), the mean is used. And
a joint announced healthy restarts its residual filter from the newest mismatch (the torque a
brake held before its release is not left to decay through the filter and be detected again).
With ``relock_held``, a joint announced free is announced **locked** once it has been still over
a whole lock window (ending at a multiple of ``lock_ticks`` ticks after the announcement) whose
readings are a constant torque the command does not move, above θ₀: the line τ̃ = a τ + c
through them fits to twice the noise θ₀/3 (:func:`~.evidence.constant_hold`; the probe makes the
command vary), with |â| < ``free_scale`` and |ĉ| > θ₀. A brake that the resolution took for a
free joint (an onset found before the brake engaged keeps the joint's last motion in the window)
shows itself so later. A free joint reads noise only (the test, repeated every window, asks for
θ₀, not the lock window's three standard errors of the mean), and a recovered or degraded
actuator reads a ≈ s.

Optionally, no joint is detected for ``recovery_grace`` s after a recovery: the residual still
carries the torque the failed actuator or the brake did not deliver, decaying through the
observer's and the residual filter's lags (time constants 1/K_O and ``residual_time``), and the
controller's command changes abruptly with the announced actuation (off by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from ..errors import DetectionConfigError
from ..model.robot import RobotModel
from ..model.selection import JointSelection
from .evidence import constant_hold, held_since_onset, holds_torque, stillness
from .fit import ChainArgs, ChainResponse, RecoveryWatch, ScaleFit
from .modes import ACTUATOR_FAILED, Decision, JointMode, announced, probe_torque

Array = NDArray[np.float64]


@dataclass(frozen=True)
class IsolationSettings:
    """Thresholds and times of :class:`FaultIsolator` (module docstring; N m, s, rad), and of
    the :class:`~.probing.ActiveProbe` (``active_probe`` > 0; off by default)."""

    observer_gain: float = 100.0
    residual_time: float = 0.005
    residual_stages: int = 1
    threshold_floor: float = 0.75
    threshold_per_tau_max: float = 0.015
    threshold_relative: float = 0.15
    threshold_velocity: float = 0.9
    confirm_ticks: int = 3
    warmup_ticks: int = 25
    onset_fraction: float = 0.3
    baseline_time: float = 0.3
    free_scale: float = 0.15
    healthy_scale: float = 0.8
    scale_step: float = 0.02
    lock_span: float = 1.5e-4
    lock_ticks: int = 10
    lock_wait: int = 10
    held_fraction: float = 0.0
    unheld_ticks: int = 0
    relock_held: bool = False
    move_span: float = 1e-3
    move_speed: float = 0.1
    unlock_speed: float = 0.1
    probe_fraction: float = 0.03
    probe_period: float = 0.04
    recovery_time: float = 0.2
    recovery_scale: float = 0.6
    recovery_ticks: int = 10
    recovery_grace: float = 0.0
    restart_on_recovery: bool = False
    recovery_probation: int = 0
    absorb_false_detections: bool = False
    false_detection_hold: float = 0.0
    false_detection_factor: float = 2.0
    false_detection_probation: int = 0
    active_probe: float = 0.0
    active_probe_period: float = 0.06
    active_probe_acceleration: float = 10.0
    history: int = 100

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise DetectionConfigError(f"{f.name} must be a finite number ≥ 0, got {v!r}")
        if not 0.0 <= self.free_scale < self.healthy_scale <= 1.0:
            raise DetectionConfigError(
                f"need 0 ≤ free_scale < healthy_scale ≤ 1, got {self.free_scale}, "
                f"{self.healthy_scale}"
            )
        if self.residual_stages < 1:
            raise DetectionConfigError(f"residual_stages must be ≥ 1, got {self.residual_stages}")
        if self.confirm_ticks < 1 or self.lock_ticks < 1 or self.history < 2:
            raise DetectionConfigError(
                "confirm_ticks and lock_ticks must be ≥ 1 and history ≥ 2 ticks, got "
                f"{self.confirm_ticks}, {self.lock_ticks}, {self.history}"
            )
        for name in ("lock_wait", "recovery_probation", "false_detection_probation"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise DetectionConfigError(f"{name} is a number of ticks, got {v!r}")
        if self.history <= self.lock_ticks + self.lock_wait or not (
            self.unheld_ticks == 0
            or (isinstance(self.unheld_ticks, int) and self.unheld_ticks < self.lock_ticks)
        ):
            raise DetectionConfigError(
                f"need lock_ticks + lock_wait < history and unheld_ticks 0 or an int below "
                f"lock_ticks, got lock_ticks={self.lock_ticks}, lock_wait={self.lock_wait}, "
                f"history={self.history}, "
                f"unheld_ticks={self.unheld_ticks!r}"
            )
        if self.false_detection_factor < 1.0:
            raise DetectionConfigError(
                f"false_detection_factor must be ≥ 1, got {self.false_detection_factor}"
            )
        if not 0.0 < self.onset_fraction < 1.0:
            raise DetectionConfigError(
                f"onset_fraction must be in (0, 1), got {self.onset_fraction}"
            )


TORQUE_SENSOR_ISOLATION = IsolationSettings(
    threshold_floor=0.15,
    threshold_per_tau_max=0.0,
    threshold_relative=0.02,
    threshold_velocity=0.0,
    baseline_time=1e6,
    unheld_ticks=3,
    relock_held=True,
    recovery_probation=0,
    absorb_false_detections=False,
)
"""Thresholds for the torque-sensor mismatch m = τ̃ − τ (N m): no model error reaches it, so the
floor is the sensor noise (σ_τ = 0.05 N m through the residual filter, about 0.022 N m, times 7),
with 2 % of the command for a sensor's gain error, and no baseline (a time constant of 10⁶ s):
there is no slow model error to absorb, and a baseline would absorb a brake's slowly growing
torque instead and announce its release as a fault. A still joint whose sensor reads no held
torque is announced free after 3 ticks (``unheld_ticks``) instead of at the end of the lock
window, and a joint announced free that is later still and reads a constant held torque above
θ₀ is locked (``relock_held``). No recovery probation, and a false detection leaves the
baseline alone: the mismatch has no memory and no model error, so a recovered joint's filter
restarts from the newest reading. No active probe (docs/detection.md says how each of these
was chosen). The other settings are the observer's."""


def lock_window(
    q: Array, n: int, onset: int, s: IsolationSettings, dt: float
) -> tuple[int, list[int], float, float, bool]:
    """Of a joint whose positions ``q`` (rad) fill the history ring (tick i at row i mod its
    length; n ticks seen, fault onset at tick ``onset``): the ticks since the onset, the rows of
    the newest min(since, ``lock_ticks``), the drift over them, the last speed (rad/s), whether
    it stopped within them and is waited for (``lock_wait``)."""
    n_h = s.history
    since = min(n - onset - 1, n_h - 1)
    recent = [(n - 1 - i) % n_h for i in range(max(2, min(since, s.lock_ticks)))]
    qs = q[recent]  # newest first
    drift, run = stillness(qs, s.lock_span)
    speed = abs(float(qs[0] - qs[1])) / dt
    stopping = s.lock_wait > 0 and 3 <= run < len(qs) and speed <= s.move_speed
    return since, recent, drift, speed, stopping and since < s.lock_ticks + s.lock_wait


def _sensing(torque_sensing: bool, velocity_filter: float, differenced: bool) -> bool:
    """``torque_sensing``, checked against the velocity options (no velocity lag with it)."""
    if torque_sensing and (velocity_filter != 0.0 or differenced):
        raise DetectionConfigError(
            "with torque_sensing (no velocity lag) velocity_filter must be 0 and differenced "
            f"False, got {velocity_filter!r}, {differenced!r}"
        )
    return torque_sensing


class FaultIsolator:
    """Per-joint detection and isolation (module docstring) at control period ``dt`` (s); with
    ``torque_sensing`` the input ``r`` of :meth:`update` is the torque-sensor mismatch
    m = τ̃ − τ, and the fit's chain has no observer stage (gain 1 instead of K_O Δt)."""

    def __init__(
        self,
        robot: RobotModel,
        settings: IsolationSettings | None = None,
        dt: float = 0.002,
        velocity_filter: float = 0.0,
        differenced: bool = False,
        torque_sensing: bool = False,
    ) -> None:
        self.robot = robot
        self.torque_sensing = _sensing(bool(torque_sensing), velocity_filter, differenced)
        self.velocity_filter = float(velocity_filter)
        self.differenced = bool(differenced)
        self.settings = s = settings or IsolationSettings()
        self.dt = float(dt)
        self.k = robot.nq
        self._a = 1.0 if self.torque_sensing else s.observer_gain * self.dt
        self._b = 1.0 - math.exp(-self.dt / s.residual_time) if s.residual_time > 0 else 1.0
        chain = (self._a, self._b, s.residual_stages, self.velocity_filter, self.differenced)
        self._chain: ChainArgs = chain  # what a torque at a joint goes through to e
        self._theta0 = s.threshold_floor + s.threshold_per_tau_max * robot.tau_max
        self.threshold_floor_per_joint = self._theta0  # θ₀, the threshold's absolute part, N m
        self._min_exc = self._theta0**2 * 4.0  # Σ φ² a fit needs before its ŝ is used, N² m²
        self._probe_amp = s.probe_fraction * robot.tau_max
        self._baseline_rate = min(1.0, self.dt / s.baseline_time) if s.baseline_time > 0 else 1.0
        self._forget = math.exp(-self.dt / s.recovery_time) if s.recovery_time > 0 else 0.0
        self._hold_ticks = round(s.false_detection_hold / self.dt)  # θ raised after a false one
        self._response = ChainResponse(chain, s.history)  # its impulse response over the history
        self.reset()

    def reset(self) -> None:
        k, n = self.k, self.settings.history
        self.modes = [JointMode.HEALTHY] * k
        self._healthy = np.ones(k, dtype=bool)  # modes[j] is HEALTHY, as an array
        self._probe_out = np.zeros(k)
        self.decisions: list[Decision] = []
        self.restarts: list[tuple[int, float]] = []  # (joint, value) for the observer
        self.false_detections = 0
        self.baseline = np.zeros(k)
        self.residual = np.zeros(k)
        self._stages = [np.zeros(k) for _ in range(self.settings.residual_stages)]  # r̄ (N m)
        self.threshold = self._theta0.copy()
        self._count = np.zeros(k, dtype=int)
        self._recovering = np.zeros(k, dtype=int)
        self._r_hist = np.zeros((n, k))  # the raw input r (the mismatch with torque sensing)
        hist = (np.zeros((n, k)) for _ in range(4))
        self._e_hist, self._tau_hist, self._q_hist, self._qd_hist = hist
        self._n = 0  # ticks seen
        self._fits: dict[int, ScaleFit] = {}
        self._provisional: set[int] = set()  # announced free before the end of the lock window
        self._probe_fits: dict[int, ScaleFit] = {}
        self._watch: dict[int, RecoveryWatch] = {}  # on probation (recovery, false detection)
        self._since: dict[int, int] = {}  # tick of the last mode change
        self._announced_scale = np.ones(k)
        self._onset = np.zeros(k, dtype=int)  # tick k₀ at which the fault began
        self._grace_until = 0  # no detection before this tick (after a recovery)
        self._raised_until = np.zeros(k, dtype=int)  # θ_j raised before it (false detection)
        self.actuation = JointSelection(k, ())
        self._t = 0.0

    def _new_fit(self, forget: float = 1.0, friction: bool = True) -> ScaleFit:
        return ScaleFit(self._chain, forget, friction)

    def _scale(self, j: int, fit: ScaleFit | None) -> float | None:
        """ŝ of joint j's ``fit``, None without a fit or while it lacks excitation."""
        return fit.scale(float(self._min_exc[j])) if fit is not None else None

    def _set(self, j: int, mode: JointMode, scale: float = 1.0, watch: int = 0) -> None:
        """Announce joint j in ``mode``; a healthy joint is put on probation for
        ``recovery_probation`` ticks after a recovery, or ``watch`` ticks (a false detection)."""
        s = self.settings
        recovered = mode is JointMode.HEALTHY and self.modes[j] in ACTUATOR_FAILED
        if recovered:
            self._grace_until = self._n + round(s.recovery_grace / self.dt)
        self.modes[j] = mode
        self._healthy[j] = mode is JointMode.HEALTHY
        self._since[j] = self._n
        self._provisional.discard(j)
        self._announced_scale[j] = scale if mode is JointMode.DEGRADED else 1.0
        self._watch.pop(j, None)
        if mode in (JointMode.FREE, JointMode.LOCKED):
            self._probe_fits[j] = self._new_fit(self._forget, friction=False)
            self._recovering[j] = 0
        if mode is JointMode.HEALTHY:
            self._fits.pop(j, None)
            self._probe_fits.pop(j, None)
            self._count[j] = 0
            restart = None
            if self.torque_sensing:  # the mismatch has no memory: neither has its filter
                restart = self._r_hist[(self._n - 1) % s.history, j]
            elif recovered and (s.restart_on_recovery or s.recovery_probation):
                restart = self.baseline[j]  # the observer's residual restarts there too
                self.restarts.append((j, float(restart)))
            ticks = s.recovery_probation if recovered else watch
            if ticks:
                self._watch[j] = RecoveryWatch(self._chain, ticks, float(self._min_exc[j]), self._n)
            if restart is not None:
                for st in self._stages:
                    st[j] = restart
                self.residual[j] = restart
        self.decisions.append(Decision(self._t, j, mode, float(scale)))
        self.actuation = announced(self.robot, self.modes, self._announced_scale, self.actuation)

    @property
    def all_healthy(self) -> bool:
        """Whether every joint is announced healthy (none detected, pending or failed)."""
        return bool(self._healthy.all())

    # ------------------------------------------------------------------ per tick
    def probe(self, t: float) -> Array:
        """Probe torque (N m, k-vector) to add to the command (:func:`probe_torque`)."""
        period = 0.0 if self.all_healthy else self.settings.probe_period  # no loop then
        return probe_torque(self.modes, self._probe_amp, period, t, self._probe_out)

    def update(
        self, t: float, q: Array, qd: Array, r: Array, tau_filtered: Array, tau_prev: Array
    ) -> JointSelection:
        """One tick at time t (s): measured (q, q̇), residual r and filtered command τ̂ of the
        observer, command of the period that just ended; returns the announced actuation
        (the same object while nothing changes)."""
        s = self.settings
        self._t = float(t)
        n_h = s.history
        row = self._n % n_h
        rf = self.residual
        if self._n == 0:
            for st in self._stages:
                st[:] = r
        else:
            x = r
            for st in self._stages:
                st += self._b * (x - st)
                x = st
        rf[:] = self._stages[-1]
        self._r_hist[row] = r
        e = rf - self.baseline
        np.abs(tau_filtered, out=self.threshold)
        self.threshold *= s.threshold_relative
        self.threshold += self._theta0
        self.threshold += s.threshold_velocity * np.abs(qd)
        if s.false_detection_hold > 0.0:
            self.threshold[self._n < self._raised_until] *= s.false_detection_factor
        self._e_hist[row] = e
        self._tau_hist[row] = tau_prev
        self._q_hist[row] = q
        self._qd_hist[row] = qd
        over = np.abs(e) > self.threshold
        healthy = self._healthy
        quiet = healthy & (np.abs(e) < s.onset_fraction * self.threshold)
        self.baseline[quiet] += self._baseline_rate * (rf[quiet] - self.baseline[quiet])
        self._count[over & healthy] += 1
        self._count[~over] = 0
        if self._n < self._grace_until:
            self._count[:] = 0
        self._n += 1
        for j in range(self.k):
            mode = self.modes[j]
            if mode is JointMode.HEALTHY:
                if j in self._watch and self._watched(
                    j, float(e[j]), float(tau_prev[j]), float(qd[j])
                ):
                    continue
                if self._count[j] >= s.confirm_ticks and self._n > s.warmup_ticks:
                    self._detect(j)
            else:
                self._follow(j, float(e[j]), float(tau_prev[j]), float(qd[j]))
        return self.actuation

    def _watched(self, j: int, e: float, tau_prev: float, qd: float) -> bool:
        """Joint j on probation: free or degraded (True) as soon as its fit says so."""
        s, watch = self.settings, self._watch[j]
        sh = watch.add(tau_prev, e, qd)
        if sh is None or sh > s.healthy_scale:
            if sh is not None or watch.left <= 0:
                del self._watch[j]
            return False
        self._fits[j], self._onset[j] = watch.fit, watch.start
        self._set(j, *((JointMode.FREE, 0.0) if sh < s.free_scale else (JointMode.DEGRADED, sh)))
        return True

    def _detect(self, j: int) -> None:
        """Fault at joint j: find the onset (module docstring, "Onset"), fit ŝ from it,
        announce the joint pending (handed to the controllers as free-swinging)."""
        s = self.settings
        n_h = s.history
        depth = min(self._n, n_h)
        lo = s.onset_fraction * self.threshold[j]
        back = 0  # ticks of the excursion, counted back from now
        while back < depth - 1 and abs(self._e_hist[(self._n - 1 - back) % n_h, j]) > lo:
            back += 1
        start = self._n - back
        first = max(self._n - depth + 1, start - back)  # the scan may start before the onset
        rows = np.arange(first, self._n) % n_h
        offsets = np.arange(start + max(1, back // 2) - first)  # k₀ − first per candidate
        fit = self._new_fit()
        k0 = first + self._response.best_onset(
            self._e_hist[rows, j], self._tau_hist[rows, j], self._qd_hist[rows, j], offsets, fit
        )
        self._fits[j] = fit
        self._onset[j] = k0
        self._set(j, JointMode.PENDING)

    def _holds_torque(self, j: int, rows: list[int]) -> bool:
        """Whether something holds joint j over ``rows``: :func:`~.evidence.holds_torque` of
        τ̃ = m + τ, or with the observer |:func:`~.evidence.observed_hold`| > ``held_fraction`` θ₀
        (always if it is 0)."""
        if not self.torque_sensing:
            if self.settings.held_fraction <= 0.0:
                return True  # no evidence asked for
            e, tau, k0 = self._e_hist[:, j], self._tau_hist[:, j], int(self._onset[j])
            held = held_since_onset(e, tau, self._n, k0, self._response, len(rows))
            return abs(held) > self.settings.held_fraction * float(self._theta0[j])
        tau = self._tau_hist[rows, j]
        return holds_torque(self._r_hist[rows, j] + tau, tau, float(self._theta0[j]))

    def _relocks(self, j: int) -> bool:
        """``relock_held``: free joint j still and held over a later lock window (docstring)."""
        s = self.settings
        if not (s.relock_held and self.torque_sensing) or (self._n - self._since[j]) % s.lock_ticks:
            return False
        win = lock_window(self._q_hist[:, j], self._n, self._n - s.lock_ticks - 1, s, self.dt)
        tau, theta0 = self._tau_hist[win[1], j], float(self._theta0[j])
        line = constant_hold(self._r_hist[win[1], j] + tau, tau, theta0)
        still = win[2] < s.lock_span and win[3] <= s.move_speed
        return still and line is not None and abs(line[0]) < s.free_scale and abs(line[1]) > theta0

    def _settle(
        self,
        j: int,
        fit: ScaleFit | None,
        since: int,
        recent: list[int],
        drift: float,
        speed: float,
    ) -> None:
        """Announce joint j locked if it has been still and held over a whole lock window,
        else by ŝ: free (also while unknown; not again), degraded or healthy."""
        s = self.settings
        if since >= s.lock_ticks and drift <= s.move_span and speed <= s.move_speed:
            if drift < s.lock_span and self._holds_torque(j, recent):
                self._set(j, JointMode.LOCKED)
                return
        sh = self._scale(j, fit)
        if sh is None or sh < s.free_scale:
            if self.modes[j] is not JointMode.FREE:
                self._set(j, JointMode.FREE, 0.0)
        elif sh <= s.healthy_scale:
            self._set(j, JointMode.DEGRADED, min(sh, 1.0))
        else:
            self.false_detections += 1
            self._raised_until[j] = self._n + self._hold_ticks
            watch = s.false_detection_probation
            if s.absorb_false_detections or (watch > 0 and not self.torque_sensing):
                self.baseline[j] = self.residual[j]  # the excursion was not the actuator's
            self._set(j, JointMode.HEALTHY, watch=watch)

    def _follow(self, j: int, e: float, tau_prev: float, qd: float) -> None:
        s = self.settings
        mode = self.modes[j]
        fit = self._fits.get(j)
        if fit is not None:
            fit.add(tau_prev, e, qd)
        elapsed = self._n - self._since[j]
        if mode is JointMode.PENDING:
            if self._n - int(self._onset[j]) - 1 < 2:  # ticks after the onset
                return
            since, recent, drift, speed, stopping = lock_window(
                self._q_hist[:, j], self._n, int(self._onset[j]), s, self.dt
            )
            if stopping or (
                drift <= s.move_span and speed <= s.move_speed and since < s.lock_ticks
            ):
                # still within the lock window, or stopped within it: wait, unless the sensor
                # reads no held torque for unheld_ticks ticks and ŝ says free (then free now,
                # resolved again later)
                n = s.unheld_ticks
                if self.torque_sensing and 0 < n <= since and not self._holds_torque(j, recent):
                    sh = self._scale(j, fit)
                    if sh is None or sh < s.free_scale:
                        self._set(j, JointMode.FREE, 0.0)
                        self._provisional.add(j)
                return
            self._settle(j, fit, since, recent, drift, speed)
            return
        if mode is JointMode.DEGRADED:
            sh = self._scale(j, fit)
            if sh is None:
                return
            if sh > s.healthy_scale:
                self._set(j, JointMode.HEALTHY)
            elif sh < s.free_scale:
                self._set(j, JointMode.FREE, 0.0)
            elif abs(sh - self._announced_scale[j]) > s.scale_step:
                self._set(j, JointMode.DEGRADED, sh)
            return
        if j in self._provisional:  # free before the lock window ended: resolved as if pending
            since, recent, drift, speed, stopping = lock_window(
                self._q_hist[:, j], self._n, int(self._onset[j]), s, self.dt
            )
            if since >= s.lock_ticks and not stopping:
                self._provisional.discard(j)
                self._settle(j, fit, since, recent, drift, speed)
                if self.modes[j] is not JointMode.FREE:
                    return
        if mode is JointMode.FREE and j not in self._provisional and self._relocks(j):
            self._set(j, JointMode.LOCKED)
            return
        if mode is JointMode.LOCKED and abs(qd) > s.unlock_speed:
            self._set(j, JointMode.HEALTHY)
            return
        probe = self._probe_fits.get(j)
        if probe is None or mode is JointMode.LOCKED:
            return
        probe.add(tau_prev, e)
        if elapsed * self.dt < s.recovery_time:
            return
        amp = float(self._probe_amp[j])
        sh = probe.scale(0.1 * amp * amp * s.recovery_time / self.dt)
        if sh is not None and sh > s.recovery_scale:
            self._recovering[j] += 1
            if self._recovering[j] >= s.recovery_ticks:
                self._set(j, JointMode.HEALTHY)
        else:
            self._recovering[j] = 0
