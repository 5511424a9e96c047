"""The stepper's step traverse (paper 2 and its sequel): from four wheels on the floor to four on top of the step.

One pure step function (:func:`traverse_step`), its phases in the state, ticks counted (no clock, no I/O):
APPROACH to the stand-off (``STANDOFF_GAP_M``) on four wheels; SWING_UP onto the rear wheels (stepper_swing_up,
its RISE in ``RISE_DURATION_S`` driving towards the step; the SHEAR -> RISE hand-over is the "first lift");
DRIVE balanced to the face; LAND the front onto the step, the height measured from the structure encoder at
the touch-down seen in the gyro; TOUCHED_DOWN, the hand-over that shears the centre of gravity forward; CLIMB,
the rear pair pressed against the face and rolled up it; ON_TOP, the axles held and the shear levelled.

Why the rear climbs instead of swinging up onto the front wheels (the paper's way): astride a 0.12 m step the
beam is pitched 23.6 deg and the centre of gravity stays at least 3.3 cm behind the front axle at any shear.
Each phase's law, the reasons for its constants and the measurement history: docs/stepper.md.

Units: rad, rad/s, m, m/s, N m. Signs as in protocol/vsbot.dbc (pitch positive front up).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from firmware.stepper.core import balancer as bal
from firmware.stepper.core import swing_up as su
from firmware.stepper.core.params import (
    NOMINAL,
    StepperParams,
    balance_pitch_rad,
    balance_psi_rad,
    cog_in_axle_frame_m,
    root_of_increasing,
    struct_gravity_torque_nm,
)

# The front tyre's distance to the face where the approach ends (the default). 0.14 m with the 1.5 s RISE:
# the rise has 4 cm less to drive on two wheels (its clearance law still keeps the tyre off the edge: >= 2.6 cm
# from it before the landing, 20 runs), DRIVE 0.14-0.18 s; 0.12 m with a 1.45 s RISE: DRIVE 0.9 s in one run
# of four (the rise ended 6 cm short and DRIVE's linear law crawled); 0.08 m with 1.4 s: DRIVE 1.0-1.3 s.
STANDOFF_GAP_M = 0.14


class TraversePhase(enum.Enum):
    APPROACH = 0
    SWING_UP = 1
    DRIVE = 2
    LAND = 3
    TOUCHED_DOWN = 4
    STANCE = 5
    CLIMB = 6
    ON_TOP = 7


@dataclass(frozen=True)
class TraverseParams:
    """``step_face_x_m``: the step's face ahead of the rear axle's start position [m] (from the mission)."""

    step_face_x_m: float
    swing_up: su.SwingUpParams
    model: StepperParams = NOMINAL
    standoff_gap_m: float = STANDOFF_GAP_M  # front tyre to the step face at the stand-off
    # Rear tyre to the step face where DRIVE ends (LAND then creeps and the hand-over rolls back a little: the
    # rear lands 4-9 cm from the face, 2-3 cm more once the climb starts). 0.09 m with LAND's fast part: the
    # rear landed 9-13 cm from it and the climb's approach took 0.7-0.95 s.
    drive_gap_m: float = 0.05
    # APPROACH: speed command from the distance, a speed PI on the rear axle, torque shared by both pairs.
    approach_speed_mps: float = 0.4
    approach_accel_mps2: float = 0.5
    approach_position_gain_per_s: float = 1.5
    approach_tolerance_m: float = 0.02
    speed_kp_nm_per_mps: float = 8.0  # 14 kg at 0.1 m: ~5 rad/s of speed bandwidth
    speed_ki_nm_per_m: float = 15.0
    # DRIVE: the balancer's speed command from the distance.
    drive_speed_mps: float = 0.3
    # SWING_UP's RISE drives too (see _rise_speed_cmd_mps): the front tyre kept ``rise_face_gap_m`` from the
    # step's edge, the edge taken ``rise_clear_margin_m`` below the lift height (the tallest step).
    rise_face_gap_m: float = 0.04
    rise_clear_margin_m: float = 0.02
    rise_lookahead_s: float = 0.3
    rise_limit_gain_per_s: float = 2.0
    rise_position_gain_per_s: float = 2.5
    rise_target_lookahead_s: float = 0.1
    rise_land_speed_mps: float = 0.15  # the rise ended this slow within ``arrive_tolerance_m``: LAND at once
    # 2.5 /s (1.2 before): DRIVE's exponential tail, after the 1.5 s RISE ends a few centimetres short,
    # 0.8 -> 0.4 s of time constant; DRIVE 0.14-0.18 s in 20 runs, heights still <= 3.4 mm off.
    drive_position_gain_per_s: float = 2.5
    # 4 cm: with the gyro's pitch drifting on two wheels the balancer can settle a few cm short (seed 1 with
    # the 0.15 m stand-off stalled 2.4 cm short for 20 s with 2 cm).
    arrive_tolerance_m: float = 0.04
    # 0.15 m/s, as the rise's own ``rise_land_speed_mps`` (0.05 before): after a rise that ended 6-7 cm short
    # (light robots) DRIVE's exponential tail kept the robot above 0.05 m/s for 0.6 s (DRIVE 0.77 s: 4.53 s
    # and 4.58-4.60 s on top in seeds 1 and 3); LAND creeps forward at ``land_speed_mps`` anyway. Seeds 0-3,
    # 20 runs each: at most 3.99 / 4.01 / 3.99 / 4.03 s (3.99 / 4.53 / 3.99 / 4.60 s before), touch-downs
    # <= 1.47 x, heights <= 5.1 mm (seed 2, the same before).
    arrive_speed_mps: float = 0.15
    # LAND, from DRIVE or the rise, once the pitch is this near the balance pitch, rising slower than
    # ``land_settled_rate_radps`` and falling slower than ``land_settled_fall_radps`` (LAND lowers it anyway:
    # 2.5 deg / 0.2 rad/s, the rise's overshoot still settling, DRIVE 0.40 -> 0.21-0.27 s with the heights
    # unchanged; 1 deg / 0.05 rad/s either way before).
    land_settled_rad: float = math.radians(2.5)
    land_settled_rate_radps: float = 0.05
    land_settled_fall_radps: float = 0.2
    land_psi_rate_radps: float = -0.1
    # LAND lowers the shear this fast first, while the balance pitch of its reference keeps the front tyre
    # more than ``land_slow_clearance_m`` above the tallest step the lift is for (the lift's edge, see
    # :meth:`land_slow_pitch_rad`): no step can be met there, so the detector is not armed yet; then at
    # ``land_psi_rate_radps`` for the touch-down. SAFE's descent (stepper_controller) lands slowly all the way.
    land_fast_psi_rate_radps: float = -0.3
    # 1.5 cm: LAND 0.95 -> 0.52-0.66 s, touch-down <= 0.61 x. 0.8 cm: the tyre met the top still fast (1.46 x)
    # and the hand-over's front bounced (up to 8 x, two SAFE in four runs).
    land_slow_clearance_m: float = 0.015
    # The reference at most 1 deg of balance pitch ahead of the gyro's pitch while fast (it lags the
    # reference by ~2.5 deg at -0.3 rad/s).
    land_fast_lead_rad: float = math.radians(1.0)
    land_speed_mps: float = 0.08  # creep forward while landing (lowering the shear alone moves the axle back)
    # LAND's pre-shift (the hand-over begun before the touch-down; 0: off): ``land_shift_delay_s`` into LAND's
    # slow part (after a fast part: not in SAFE's descent) the shear moves forward at this rate, towards the
    # hand-over's, while the balancer holds a pitch falling at ``land_shift_pitch_rate_radps`` (its pitch0
    # input) instead of the shear's balance pitch: a nose-down fall controlled by the rear wheel. 0.5 rad/s:
    # LAND 0.59 -> 0.45 s; with the torque bound below and ``climb_on_psi``: 20/20 in 4.63-4.92 s (4.77-5.13
    # s without), touch-down <= 1.52 x (<= 1.56 x without); 1.0 rad/s (no torque bound): 2.57 x.
    land_shift_rate_radps: float = 0.5
    # 0.1 s: the pitch has caught up with the slow part's reference, so the balance pitch at the pre-shift's
    # start (the height's, see traverse_step) is an equilibrium: heights -0.2..-2.6 mm (0.05 s: -3.3..-5.0 mm,
    # the pitch still lagging the fast part; the shear's balance pitch at the touch, the old way: +2..+3.8 mm).
    land_shift_delay_s: float = 0.1
    # -0.06 rad/s: the front's touch-down 1.72-1.84 x; -0.09: up to 2.09 x; -0.04: no softer (1.78-1.81 x).
    land_shift_pitch_rate_radps: float = -0.06
    # The shear at most this far ahead of the falling pitch's balance shear (the supervisor's tip margin is
    # 20 deg off the balance pitch); not reached at 0.5 rad/s (10 deg: the same times and forces).
    land_shift_max_rad: float = math.radians(12.0)
    # The balancer's speed command while pre-shifting (its creep, as LAND's); 0.25 m/s: the rear landed no
    # nearer the face (the shear's reaction rolls it back ~2 cm), touch-down up to 1.99 x.
    land_shift_speed_mps: float = 0.08
    # The rear wheel's torque bound while pre-shifting: at the touch the front's bounce kicks the pitch rate
    # and the balancer answered with -9.4 N m, the rear tyre slipped and the odometry lost 3.5 cm (seed 0,
    # tests/integration/test_stepper_telemetry_side.py); 4 N m: no slip (< 3 mm), the front's touch-down 1.43-
    # 1.52 x instead of 1.72-1.84 x (no bounce).
    land_shift_max_torque_nm: float = 4.0
    touch_rate_radps: float = -0.03
    touch_ticks: int = 10
    arm_ticks: int = 100
    psi_kp_nm_per_rad: float = 400.0
    psi_kd_nm_per_radps: float = 40.0
    struct_inertia_kgm2: float = 1.0  # beam and legs on the shear joint, for the acceleration feedforward
    speed_filter_s: float = 0.005
    # TOUCHED_DOWN (2 -> 4 with the front on the step): the CoG sheared forward to this fraction of the way
    # from the rear axle to the front one (horizontally), on a minimum-jerk ramp; 0.8 is the climb's.
    shift_fraction: float = 0.8
    # 1.8 s (2 s before): the front, a millimetre up while the shear accelerates, re-lands as the ramp turns,
    # at <= 1.65 x the static wheel load in vsbot stepper-trials (20 runs, seed 0); 1.6 s: 2.09 x.
    shift_duration_s: float = 1.8
    shift_settle_s: float = 0.0
    hold_fade_pitch_rad: float = 0.005  # the rear axle hold fades out as the nose rises by this much
    stance_ticks: int = 0  # the hand-over already ends at the climb's shear
    # CLIMB: the CoG sheared to this fraction of the way to the front axle (scheduled on the pitch), then
    # both pairs drive forward, the front with ``climb_front_ratio`` x the rear's torque (a speed PI on the
    # rear odometry): the rear tyre rolls up the face and over its edge.
    climb_fraction: float = 0.8
    climb_shear_s: float = 0.0  # a ramp to the climb's shear first (none: the hand-over went there)
    # > 0: the climb drives this long before the hand-over's ramp ends, from 0.6 s of the 1.8 s ramp, while
    # the front is still ~1 mm up (it re-lands as the ramp turns): 0.9 s was 0.05-0.17 s slower with the
    # front's re-landing <= 1.65 x; 1.25 s: three runs of four SAFE (the front bounced at ~3 x and the rear
    # met the face still heavy; with the 2 s ramp 1.2 s tipped a run in four), before the nose guard and
    # the shear capped at its schedule (``climb_nose_guard``, CLIMB). With them 1.15 s (1.05 s before): 0.05-
    # 0.1 s sooner on top; 1.2 s: 20/20 in 3.79-3.97 s, but on a 0.11 m step (height detected) the front
    # chattered and took the rear's impact on the face at 2.3-2.4 x (runs 0, 2); without the guard seed 0's
    # run 8 bounced its front and re-landed it at 3.6 x.
    climb_overlap_s: float = 1.15
    # True: the climb starts once the hand-over's ramp has reached the shear at which it starts without the
    # pre-shift (sooner than the scaled time): runs 0 / 1 / 8 4.63 / 4.92 / 4.79 s instead of 4.71 / 4.98 /
    # 4.86 s (20/20, <= 1.52 x). Before the pre-shift's torque bound the front bounced at the touch and this
    # re-landed it at 3.06 x (seed 0, run 8: the climb driving while the front was still off).
    climb_on_psi: bool = True
    # 1.0 rad/s (0.5 before): at the climb's 0.3 m/s the pitch falls at up to 1.5 rad/s and the scheduled
    # shear has ~20 deg to come back over the corner.
    climb_psi_rate_radps: float = 1.0
    climb_psi_filter_s: float = 0.1  # the scheduled shear follows the pitch through this low-pass
    # Up the face and over the corner. 0.15 m/s before; 0.2 m/s then hopped the rear off the edge's corner
    # (2.85 x): the hand-over's shear ramp still ran on to the astride shear while the pitch fell, so the CoG
    # passed the front axle's (now capped at the pitch's schedule, see CLIMB). Since: 0.22 m/s 4.17-4.36 s
    # (runs 0-3), 0.3 m/s 4.00-4.25 s, 0.4 m/s 4.06-4.23 s (no gain: the torque bound).
    climb_speed_mps: float = 0.3
    # Into the face, until the pitch has fallen by ``climbing_pitch_rad`` (0.1: -> 8.4 s). 0.25 m/s (0.15 before):
    # the rear meets the face at 0.25-0.3 m/s, its contact <= 1.56 x (light: 80 % on the front); 0.35 m/s
    # into it gave 2.2 x (a face contact at v ~ 0.3 m/s is ~1.8 x).
    climb_contact_speed_mps: float = 0.25
    climbing_pitch_rad: float = math.radians(0.5)
    # 0.3 m/s (0.25 before) while the rear tyre is farther than ``climb_near_gap_m`` (0.02 m, 0.05 before) from
    # the mission's face; with the 0.25 m/s contact speed there is little to brake. Before the shear's cap
    # at its schedule this failed run 0 (the rear over the corner with the CoG past the front axle, SAFE).
    climb_approach_speed_mps: float = 0.3
    climb_near_gap_m: float = 0.02
    # 0.75: 0.1-0.2 s sooner at the face than 0.5; 1.0 hopped the rear pair over the edge in one run of 20.
    climb_accel_mps2: float = 0.75
    climb_front_ratio: float = 1.6
    climb_max_torque_nm: float = 8.0
    # 300 (120 before): the torque against the face builds within ~0.15 s instead of ~0.4 s (the rear sat at
    # the face, the torque winding up): 0.06-0.12 s sooner on top (runs 0-3), touch-downs unchanged.
    climb_ki_nm_per_m: float = 300.0
    # Over the corner (the pitch down by ``climb_top_drop`` of the astride pitch) the rear only rolls onto the
    # top, at ``climb_top_speed_mps``: 0.22 m/s (0.15 before) 0.1-0.17 s sooner; 0.26-0.3 m/s: on top as soon,
    # but a pair bounced on the top (all four on top 0.6-1.5 s later).
    climb_top_drop: float = 0.6
    climb_top_speed_mps: float = 0.22
    # Traction control on the front pair (see CLIMB): its torque cut by ``climb_slip_gain_nm_per_mps`` per m/s
    # its rolling speed outruns the rear's (the reference's) by more than ``climb_slip_tolerance_mps``. Without
    # it a 1.4 s hand-over ramp re-landed the spinning front at 3.2 x (the climb's front torque spun it up to
    # 25 rad/s while it was 1 mm up). 0.25 m/s (0.1 and 0.03 tried): 0.03-0.08 s sooner on top, the same forces.
    climb_slip_tolerance_mps: float = 0.25
    climb_slip_gain_nm_per_mps: float = 30.0
    # The nose guard (see CLIMB): before the rear climbs, a nose rising more than ``climb_nose_free_rad`` above
    # its resting pitch (the pitch low-passed over ``climb_nose_ref_s``) fades the rear's drive out as in
    # TOUCHED_DOWN and the nose-down torque acts; the speed integral does not wind up meanwhile. Measured from
    # the touch-down's pitch instead (0.2-0.3 deg below the resting one when the front bounced) it held the
    # rear back all the way to the face: 4.34 s in run 8.
    climb_nose_guard: bool = True
    climb_nose_free_rad: float = 0.003
    climb_nose_ref_s: float = 0.3
    on_top_drop: float = 0.8  # the pitch down by this share of the astride pitch ...
    on_top_rate_radps: float = 0.02  # ... and slower than this for ``on_top_ticks``
    climb_max_m: float = 0.6  # or the rear rolled this far since the touch-down (~0.35 m to be on top)
    on_top_ticks: int = 50
    on_top_advance_m: float = 0.1
    # ON_TOP: the shear back to the CoG midway between the axles, this slowly: its reaction unloads a pair, and
    # with the rear on top but light a contact flickered off (1.0 s: +0.43 s to all four on top in one run of
    # four with the climb at 1.0 m/s^2; 0.5 s: +0.35-0.4 s in every run).
    level_duration_s: float = 2.0
    hold_kp_nm_per_m: float = 300.0
    hold_kd_nm_per_mps: float = 30.0
    position_bound_m: float = 0.3  # the balancer's max_position_error_m on two wheels (see __post_init__)
    balancer: bal.BalancerParams = field(init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step_face_x_m) and self.step_face_x_m > 0.0):
            raise ValueError(f"the step face must be a finite distance ahead, not {self.step_face_x_m} m")
        # The balancer's position error bound, for the swing-up's RISE and DRIVE alike: RISE creeps ~0.2 m
        # forward while its position reference stays at the lift, and with the default 0.3 m bound DRIVE
        # first rolls back towards it. 0.05 m: DRIVE 2.2 -> 1.7 s, but in vsbot stepper-trials (20 runs,
        # seed 0) two heights came out +6.0 and +8.1 mm off (0.1 m: +6.1; 0.3 m: <= +3.0), so 0.3 it is.
        balancer = replace(self.swing_up.balancer, max_position_error_m=self.position_bound_m)
        object.__setattr__(self, "swing_up", replace(self.swing_up, balancer=balancer))
        object.__setattr__(self, "balancer", balancer)

    @property
    def standoff_x_m(self) -> float:
        """Rear axle at the stand-off: the front tyre ``standoff_gap_m`` short of the face."""
        m = self.model
        return self.step_face_x_m - m.wheelbase_m - m.wheel_radius_m - self.standoff_gap_m

    @property
    def land_slow_pitch_rad(self) -> float:
        """LAND's fast lowering ends where the balance pitch puts the front tyre ``land_slow_clearance_m``
        above the tallest step the lift is for (its edge ``rise_clear_margin_m`` below the lift height)."""
        base = self.model.wheelbase_m
        edge_m = base * math.sin(self.swing_up.target_pitch_rad) - self.rise_clear_margin_m
        return math.asin(max(-1.0, min(1.0, (edge_m + self.land_slow_clearance_m) / base)))

    @property
    def drive_x_m(self) -> float:
        """Rear axle when the front lands: its tyre ``drive_gap_m`` short of the face."""
        return self.step_face_x_m - self.model.wheel_radius_m - self.drive_gap_m


# The swing-up's RISE for the traverse (its own default, 3 s, is for the hold test). 1.5 s (1.6 s before)
# with the 0.14 m stand-off: touch-down ~0.08 s sooner, max pitch 31.5-32.6 deg; 1.3 s: one run in four
# crashed (before the stand-off's change); 1.45 s with the 0.18 m stand-off only moved the time into DRIVE.
RISE_DURATION_S = 1.5


def traverse_params(step_face_x_m: float, target_pitch_rad: float, **kwargs: float) -> TraverseParams:
    """The traverse onto the rear wheels to ``target_pitch_rad`` with its swing-up's RISE in
    :data:`RISE_DURATION_S` (``kwargs`` override TraverseParams' defaults)."""
    swing_up = su.swing_up_params("rear", target_pitch_rad, rise_duration_s=RISE_DURATION_S)
    return TraverseParams(step_face_x_m=step_face_x_m, swing_up=swing_up, **kwargs)  # type: ignore[arg-type]


class TraverseInputs(NamedTuple):
    pitch_rad: float  # attitude estimate
    pitch_rate_radps: float  # gyro minus its bias estimate
    wheel_rear_rad: float  # unwrapped encoder angles against the legs
    wheel_front_rad: float
    psi_rad: float  # the shear, absolute


class TraverseState(NamedTuple):
    phase: TraversePhase = TraversePhase.APPROACH
    tick: int = 0
    phase_ticks: int = 0
    initialized: bool = False
    x0_m: float = 0.0  # rear axle odometry at the start
    last_wheel_rad: float = 0.0
    last_psi_rad: float = 0.0
    wheel_rate_radps: float = 0.0
    psi_rate_radps: float = 0.0
    speed_ref_mps: float = 0.0
    speed_integral_m: float = 0.0
    psi_hold_rad: float = 0.0  # the shear held on four wheels / the start of a shear ramp
    swing_up: su.SwingUpState = su.SwingUpState()
    lift_tick: int = -1  # the swing-up's hand-over (first lift); -1 before
    touch_tick: int = -1
    touch_count: int = 0
    falling_ticks: int = 0  # LAND: ticks the pitch has been falling; the detector arms after arm_ticks
    land_fast: bool = True  # LAND may still lower the shear fast (False: from the slow part on, and in SAFE)
    touch_pitch_sum_rad: float = 0.0  # gyro pitch, summed over the detection window
    touch_balance_sum_rad: float = 0.0  # the balance pitch of the measured shear, summed likewise
    psi_ref_rad: float = 0.0
    height_m: float = math.nan  # the detected step height, from the structure encoder (balance pitch)
    gyro_height_m: float = math.nan  # the same from the gyro's integrated pitch (drifts: for comparison)
    last_front_rad: float = 0.0
    front_rate_radps: float = 0.0  # filtered front wheel rate against its leg
    hold_rear_x_m: float = 0.0  # axle positions held on four wheels (odometry, absolute)
    hold_front_x_m: float = 0.0
    psi_to_rad: float = 0.0  # the end of the current shear ramp
    touch_pitch_rad: float = 0.0  # the gyro's pitch at the touch-down (the step holds it there)
    ramp_elapsed0_s: float = 0.0  # CLIMB: where on its shear ramp it started [s] ...
    ramp_duration_s: float = 0.0  # ... and that ramp's length (0: none)
    on_top_held: bool = False  # ON_TOP: advanced onto the top, axles held
    on_top_count: int = 0
    on_top_tick: int = -1
    slow_ticks: int = 0  # LAND: ticks in its slow part
    land_had_fast: bool = False  # LAND began with its fast part (a traverse's LAND, not SAFE's descent)
    nose_ref_rad: float = math.nan  # CLIMB: the resting pitch the nose guard measures the nose's rise from (NaN:
    # the pitch at the climb's first driving tick)
    shift_left: float = 1.0  # TOUCHED_DOWN: the share of its ramp left after LAND's pre-shift (1: all of it)
    climb_psi_rad: float = math.inf  # TOUCHED_DOWN: the climb starts once its ramp is here (as without pre-shift)
    shift_pitch0_rad: float = math.nan  # LAND's pre-shift: the gyro pitch at its start ...
    shift_balance0_rad: float = math.nan  # ... and the balance pitch of the measured shear then


class TraverseOutput(NamedTuple):
    front_nm: float
    rear_nm: float
    struct_nm: float
    phase: TraversePhase
    four_wheels_expected: bool  # four wheels down (APPROACH, SHEAR, SHIFT...): the attitude may use the ground
    reference_pitch_rad: float = 0.0  # the pitch four wheels down imply (0 on the floor, asin(h / B) astride)


def initial_traverse() -> TraverseState:
    return TraverseState()


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def _four_wheel_struct(
    params: TraverseParams,
    state: TraverseState,
    inputs: TraverseInputs,
    wheels_nm: float,
    psi_ref: float,
    rate: float,
    accel: float = 0.0,
) -> float:
    model = params.model
    struct = struct_gravity_torque_nm(model, inputs.psi_rad, inputs.pitch_rad, "rear")
    struct += wheels_nm  # both wheel motors' reaction on the legs
    struct += params.psi_kp_nm_per_rad * (psi_ref - inputs.psi_rad)
    struct += params.psi_kd_nm_per_radps * (rate - state.psi_rate_radps)
    struct += params.struct_inertia_kgm2 * accel
    low, high = bal.struct_torque_bounds_nm(model, state.psi_rate_radps)
    return max(low, min(high, struct))


def _share(model: StepperParams, total_nm: float, wheel_rate_radps: float) -> float:
    low, high = bal.wheel_torque_bounds_nm(model, wheel_rate_radps)
    return max(low, min(high, total_nm / 2.0))


class _Tick(NamedTuple):
    """What every phase reads of this tick: the rear axle's odometry, absolute and from the start [m], the
    rear axle's ground speed [m/s] and the rear wheel's filtered rate against its leg [rad/s]."""

    x_abs_m: float
    x_m: float
    speed_mps: float
    wheel_rate_radps: float


def traverse_step(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float
) -> tuple[TraverseState, TraverseOutput]:
    """One tick: the new state and the three motor torques [N m].

    The filters and the odometry are the same for every phase (:func:`_measure`); the phase's own step (one
    free function per phase, as PX4's, in :data:`_PHASE_STEPS`) does the rest and names the next phase.
    """
    state, tick = _measure(state, inputs, params, dt_s)
    return _PHASE_STEPS[state.phase](state, inputs, params, dt_s, tick)


def _measure(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float
) -> tuple[TraverseState, _Tick]:
    """The tick counted, the wheel, shear and front wheel rates filtered, and the rear axle's odometry."""
    r = params.model.wheel_radius_m
    x_abs = r * (inputs.wheel_rear_rad + inputs.psi_rad - inputs.pitch_rad)
    if not state.initialized:
        state = state._replace(
            initialized=True,
            x0_m=x_abs,
            last_wheel_rad=inputs.wheel_rear_rad,
            last_psi_rad=inputs.psi_rad,
            psi_hold_rad=inputs.psi_rad,
            last_front_rad=inputs.wheel_front_rad,
        )
    alpha = dt_s / (params.speed_filter_s + dt_s)
    wheel_rate = state.wheel_rate_radps + alpha * (
        (inputs.wheel_rear_rad - state.last_wheel_rad) / dt_s - state.wheel_rate_radps
    )
    psi_rate = state.psi_rate_radps + alpha * ((inputs.psi_rad - state.last_psi_rad) / dt_s - state.psi_rate_radps)
    front_rate = state.front_rate_radps + alpha * (
        (inputs.wheel_front_rad - state.last_front_rad) / dt_s - state.front_rate_radps
    )
    state = state._replace(
        tick=state.tick + 1,
        phase_ticks=state.phase_ticks + 1,
        last_wheel_rad=inputs.wheel_rear_rad,
        last_psi_rad=inputs.psi_rad,
        wheel_rate_radps=wheel_rate,
        psi_rate_radps=psi_rate,
        last_front_rad=inputs.wheel_front_rad,
        front_rate_radps=front_rate,
    )
    speed = r * (wheel_rate + psi_rate - inputs.pitch_rate_radps)
    return state, _Tick(x_abs, x_abs - state.x0_m, speed, wheel_rate)


def _approach(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, tick: _Tick
) -> tuple[TraverseState, TraverseOutput]:
    x, speed = tick.x_m, tick.speed_mps
    wanted = _clip(params.approach_position_gain_per_s * (params.standoff_x_m - x), params.approach_speed_mps)
    step = params.approach_accel_mps2 * dt_s
    speed_ref = state.speed_ref_mps + _clip(wanted - state.speed_ref_mps, step)
    error = speed_ref - speed
    integral = state.speed_integral_m + error * dt_s
    total = params.speed_kp_nm_per_mps * error + params.speed_ki_nm_per_m * integral
    wheel = _share(params.model, total, tick.wheel_rate_radps)
    struct = _four_wheel_struct(params, state, inputs, 2.0 * wheel, state.psi_hold_rad, 0.0)
    state = state._replace(speed_ref_mps=speed_ref, speed_integral_m=integral)
    if abs(params.standoff_x_m - x) < params.approach_tolerance_m and abs(speed) < params.arrive_speed_mps:
        state = state._replace(phase=TraversePhase.SWING_UP, phase_ticks=0)
    return state, TraverseOutput(wheel, wheel, struct, TraversePhase.APPROACH, True)


def _swing_up(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, tick: _Tick
) -> tuple[TraverseState, TraverseOutput]:
    x, speed = tick.x_m, tick.speed_mps
    command = 0.0
    if state.swing_up.phase is not su.SwingUpPhase.SHEAR:
        command = _rise_speed_cmd_mps(params, x, speed, inputs.pitch_rad)
    su_inputs = su.SwingUpInputs(
        inputs.pitch_rad, inputs.pitch_rate_radps, inputs.wheel_rear_rad, inputs.psi_rad, command
    )
    sw, out = su.swing_up_step(state.swing_up, su_inputs, params.swing_up, dt_s)
    state = state._replace(swing_up=sw)
    if state.lift_tick < 0 and sw.phase is not su.SwingUpPhase.SHEAR:
        state = state._replace(lift_tick=state.tick)
    if sw.phase is su.SwingUpPhase.BALANCED:
        # The balancer's position reference restarts where the robot is: the rise creeps ahead of it
        # (the lean it takes), and DRIVE or LAND's constant creep then first rolled back towards it
        # (0.3 m of bound: ~0.7 s lost).
        sw = sw._replace(balancer=sw.balancer._replace(x_ref_m=sw.balancer.x_m))
        state = state._replace(
            phase=TraversePhase.DRIVE, phase_ticks=0, psi_ref_rad=params.swing_up.psi_target_rad, swing_up=sw
        )
        # The rise drove there: DRIVE skipped, if the balancer has settled (see _balance_settled).
        there = abs(params.drive_x_m - x) < params.arrive_tolerance_m and abs(speed) < params.rise_land_speed_mps
        settled = _balance_settled(params, inputs)
        if there and settled:
            state = state._replace(phase=TraversePhase.LAND)
    shear = sw.phase is su.SwingUpPhase.SHEAR  # four wheels still down: the attitude may use the ground
    return state, TraverseOutput(out.front_nm, out.rear_nm, out.struct_nm, TraversePhase.SWING_UP, shear)


def _drive(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, tick: _Tick
) -> tuple[TraverseState, TraverseOutput]:
    x, speed = tick.x_m, tick.speed_mps
    # The command from the balancer's own position reference (the plan), not the measured position:
    # the plan converges on drive_x without overshoot and the balancer tracks the plan; the same law on
    # the measured position overshot by 3 cm once the reference no longer lagged (the rear tyre met
    # the face while landing).
    planned = state.swing_up.balancer.x_ref_m - state.x0_m
    command = _clip(params.drive_position_gain_per_s * (params.drive_x_m - planned), params.drive_speed_mps)
    bal_inputs = bal.BalancerInputs(
        inputs.pitch_rad, inputs.pitch_rate_radps, inputs.wheel_rear_rad, inputs.psi_rad, state.psi_ref_rad, command
    )
    balancer, out = bal.balancer_step(state.swing_up.balancer, bal_inputs, params.balancer, dt_s)
    state = state._replace(swing_up=state.swing_up._replace(balancer=balancer))
    # There by the measured or the planned position: the balancer holds the robot a few centimetres
    # off its reference where its pitch offset (the CoG the model does not know) asks for it, and with
    # the command on the plan nothing drives that error away (seed 0, run 8: stalled 4.1 cm past).
    near = min(abs(params.drive_x_m - x), abs(params.drive_x_m - planned)) < params.arrive_tolerance_m
    if near and abs(speed) < params.arrive_speed_mps and _balance_settled(params, inputs):
        # The position reference restarts where the robot is (as from the rise, see SWING_UP): it may
        # still lag by the rise's creep, and LAND would roll back towards it.
        balancer = balancer._replace(x_ref_m=balancer.x_m)
        state = state._replace(
            phase=TraversePhase.LAND, phase_ticks=0, swing_up=state.swing_up._replace(balancer=balancer)
        )
    return state, TraverseOutput(out.front_nm, out.rear_nm, out.struct_nm, TraversePhase.DRIVE, False)


class _LandShear(NamedTuple):
    """LAND's shear rate this tick and how it was chosen (see :func:`_land_shear`)."""

    fast: bool  # the fast part: the tyre above the slow zone
    slow_ticks: int
    shifting: bool  # the pre-shift
    pitch0_rad: float  # the pre-shift's pitch reference for the balancer (NaN: none)
    rate_radps: float


def _land_shear(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float
) -> tuple[TraverseState, _LandShear]:
    """LAND's shear rate: fast, slow or the pre-shift's, and the pre-shift's start remembered."""
    model = params.model
    # Fast while the gyro's pitch has the tyre above the slow zone; the reference leads the pitch by at most
    # ``land_fast_lead_rad`` of balance pitch (the pitch lags it: on the reference alone the fast part ended
    # with the tyre still 2.5 cm up).
    slow_pitch = params.land_slow_pitch_rad
    fast = state.land_fast and inputs.pitch_rad > slow_pitch
    leading = balance_pitch_rad(model, state.psi_ref_rad, "rear") < slow_pitch - params.land_fast_lead_rad
    rate = params.land_fast_psi_rate_radps if fast and not leading else params.land_psi_rate_radps
    slow_ticks = 0 if fast else state.slow_ticks + 1
    state = state._replace(land_had_fast=state.land_had_fast or fast)
    # The pre-shift (see ``land_shift_rate_radps``): only after a fast part, so that the tyre is within
    # ``land_slow_clearance_m`` of the tallest step's top (SAFE's descent is slow from any height).
    shifting = (
        params.land_shift_rate_radps > 0.0 and state.land_had_fast and slow_ticks * dt_s > params.land_shift_delay_s
    )
    pitch0 = math.nan
    if shifting:
        if not math.isfinite(state.shift_pitch0_rad):
            state = state._replace(
                shift_pitch0_rad=inputs.pitch_rad,
                shift_balance0_rad=balance_pitch_rad(model, inputs.psi_rad, "rear"),
            )
        elapsed = (slow_ticks * dt_s) - params.land_shift_delay_s
        pitch0 = state.shift_pitch0_rad + params.land_shift_pitch_rate_radps * elapsed
        limit = balance_psi_rad(model, pitch0 + params.land_shift_max_rad, "rear")
        rate = params.land_shift_rate_radps if state.psi_ref_rad < limit else 0.0
    return state, _LandShear(fast, slow_ticks, shifting, pitch0, rate)


def _land(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, tick: _Tick
) -> tuple[TraverseState, TraverseOutput]:
    model, b = params.model, params.balancer
    state, shear = _land_shear(state, inputs, params, dt_s)
    rate = shear.rate_radps
    psi_ref = max(state.psi_ref_rad + rate * dt_s, -model.struct_range_rad + model.struct_limit_switch_rad)
    lead = b.psi_kd_nm_per_radps / b.psi_kp_nm_per_rad * rate
    bal_inputs = bal.BalancerInputs(
        inputs.pitch_rad,
        inputs.pitch_rate_radps,
        inputs.wheel_rear_rad,
        inputs.psi_rad,
        psi_ref + lead,
        params.land_shift_speed_mps if shear.shifting else params.land_speed_mps,
        shear.pitch0_rad,
    )
    balancer, out = bal.balancer_step(state.swing_up.balancer, bal_inputs, b, dt_s)
    if shear.shifting:
        rear_nm = _clip(out.rear_nm, params.land_shift_max_torque_nm)
        # The reaction feedforward follows the bounded torque, within the structure motor's bounds (the
        # balancer's struct torque may already be at them: 30.4 N m went out once, outside the DBC's range).
        s_low, s_high = bal.struct_torque_bounds_nm(model, balancer.psi_rate_radps)
        struct_nm = max(s_low, min(s_high, out.struct_nm + rear_nm - out.rear_nm))
        out = out._replace(rear_nm=rear_nm, struct_nm=struct_nm)
    state = state._replace(
        swing_up=state.swing_up._replace(balancer=balancer), psi_ref_rad=psi_ref, slow_ticks=shear.slow_ticks
    )
    state = _land_touch_down(state, inputs, params, tick, shear.fast)
    return state, TraverseOutput(out.front_nm, out.rear_nm, out.struct_nm, TraversePhase.LAND, False)


def _land_touch_down(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, tick: _Tick, fast: bool
) -> TraverseState:
    """LAND's touch-down detector: the pitch stops falling for ``touch_ticks``; then the height and TOUCHED_DOWN."""
    model = params.model
    r = model.wheel_radius_m
    # The balance pitch the height is taken from: the measured shear's, or while pre-shifting the one at
    # the pre-shift's start plus the gyro's pitch change since (a fraction of a second: little drift).
    if math.isfinite(state.shift_pitch0_rad):
        balance_now = state.shift_balance0_rad + inputs.pitch_rad - state.shift_pitch0_rad
    else:
        balance_now = balance_pitch_rad(model, inputs.psi_rad, "rear")
    # Fast, the tyre is still above any step the lift is for: the detector is not armed yet.
    falling = 0 if fast else state.falling_ticks + (inputs.pitch_rate_radps < params.touch_rate_radps)
    state = state._replace(falling_ticks=falling, land_fast=fast)
    armed = falling >= params.arm_ticks  # the pitch must have come down first: not the balancer's overshoot
    if armed and inputs.pitch_rate_radps > params.touch_rate_radps:
        state = state._replace(
            touch_count=state.touch_count + 1,
            touch_pitch_sum_rad=state.touch_pitch_sum_rad + inputs.pitch_rad,
            touch_balance_sum_rad=state.touch_balance_sum_rad + balance_now,
        )
    else:
        state = state._replace(touch_count=0, touch_pitch_sum_rad=0.0, touch_balance_sum_rad=0.0)
    if state.touch_count < params.touch_ticks:
        return state
    pitch = state.touch_balance_sum_rad / state.touch_count
    height = model.wheelbase_m * math.sin(pitch)
    astride = math.asin(height / model.wheelbase_m)
    psi_to = four_wheel_psi_rad(model, astride, params.shift_fraction)
    full = psi_to - balance_psi_rad(model, astride, "rear")
    left = max(0.1, min(1.0, (psi_to - inputs.psi_rad) / full)) if full > 0.0 else 1.0
    # The hand-over's ramp shortened by the share of its shear the pre-shift has done (the same peak
    # rate); the climb's start scaled with it (climb_overlap_s is for the full ramp).
    start_s, _ = su.min_jerk(1.0 - params.climb_overlap_s / params.shift_duration_s)
    return state._replace(
        shift_left=left,
        climb_psi_rad=psi_to - full * (1.0 - start_s),
        phase=TraversePhase.TOUCHED_DOWN,
        phase_ticks=0,
        touch_tick=state.tick,
        height_m=height,
        gyro_height_m=model.wheelbase_m * math.sin(state.touch_pitch_sum_rad / state.touch_count),
        psi_hold_rad=inputs.psi_rad,
        psi_ref_rad=inputs.psi_rad,
        psi_to_rad=four_wheel_psi_rad(model, math.asin(height / model.wheelbase_m), params.shift_fraction),
        touch_pitch_rad=inputs.pitch_rad,
        hold_rear_x_m=tick.x_abs_m,
        hold_front_x_m=r * (inputs.wheel_front_rad + inputs.psi_rad - inputs.pitch_rad),
    )


def _touched_down(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, tick: _Tick
) -> tuple[TraverseState, TraverseOutput]:
    model = params.model
    rear, front = _hold_axles(params, state, inputs, tick.speed_mps)
    # 2 -> 4: both axles held, the CoG sheared forward on a minimum-jerk ramp, and the rear wheel's
    # torque keeps the nose on the step (see _nose_down_nm).
    elapsed = state.phase_ticks * dt_s
    shift_s = params.shift_duration_s * state.shift_left
    psi_ref, rate = su.ramp_rad(state.psi_hold_rad, state.psi_to_rad, elapsed, shift_s)
    # The axle hold would cancel the nose-down torque (it moves the axle back): it fades out while the
    # nose is up.
    lift = inputs.pitch_rad - state.touch_pitch_rad
    rear = rear * max(0.0, min(1.0, 1.0 - lift / params.hold_fade_pitch_rad))
    rear += _nose_down_nm(params, state, inputs)
    low, high = bal.wheel_torque_bounds_nm(model, state.wheel_rate_radps)
    rear = max(low, min(high, rear))
    struct = _four_wheel_struct(params, state, inputs, rear + front, psi_ref, rate)
    state = state._replace(psi_ref_rad=psi_ref)
    if params.climb_overlap_s > 0.0 and (
        elapsed >= shift_s - params.climb_overlap_s * state.shift_left
        or (params.climb_on_psi and psi_ref >= state.climb_psi_rad)
    ):
        # The climb's drive starts while the shear still finishes its ramp (the rear is light already).
        state = state._replace(
            phase=TraversePhase.CLIMB,
            phase_ticks=0,
            ramp_elapsed0_s=elapsed,
            ramp_duration_s=shift_s,
            speed_ref_mps=0.0,
            speed_integral_m=0.0,
        )
    elif elapsed >= shift_s + params.shift_settle_s:
        state = state._replace(phase=TraversePhase.STANCE, phase_ticks=0, psi_hold_rad=state.psi_to_rad)
    return state, TraverseOutput(front, rear, struct, TraversePhase.TOUCHED_DOWN, False)


def _stance(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, tick: _Tick
) -> tuple[TraverseState, TraverseOutput]:
    pitch_ref = _astride_pitch_rad(params.model, state.height_m)
    rear, front = _hold_axles(params, state, inputs, tick.speed_mps)
    # Four wheels down astride the step's edge, both axles and the shear held. The attitude is not
    # pulled to the astride pitch: asin(h / B) with the detected h is ~0.4 deg off (its +2 mm), more
    # than the gyro has drifted since the touch-down.
    struct = _four_wheel_struct(params, state, inputs, rear + front, state.psi_hold_rad, 0.0)
    if state.phase_ticks >= params.stance_ticks:
        state = state._replace(
            phase=TraversePhase.CLIMB,
            phase_ticks=0,
            psi_ref_rad=state.psi_hold_rad,
            psi_to_rad=four_wheel_psi_rad(params.model, inputs.pitch_rad, params.climb_fraction),
            speed_ref_mps=0.0,
            speed_integral_m=0.0,
            ramp_elapsed0_s=0.0,
            ramp_duration_s=params.climb_shear_s,
        )
    return state, TraverseOutput(front, rear, struct, TraversePhase.STANCE, False, pitch_ref)


def _climb(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, tick: _Tick
) -> tuple[TraverseState, TraverseOutput]:
    pitch_ref = _astride_pitch_rad(params.model, state.height_m)
    rear, front = _hold_axles(params, state, inputs, tick.speed_mps)
    ramp = state.ramp_elapsed0_s + state.phase_ticks * dt_s  # on the shear ramp: the climb's own, or the hand-over's
    psi_ref, rate = _climb_shear(state, inputs, params, dt_s, ramp)
    state = state._replace(psi_ref_rad=psi_ref)
    if ramp >= state.ramp_duration_s - params.climb_overlap_s:
        state, rear, front = _climb_drive(state, inputs, params, dt_s, tick, pitch_ref)
    struct = _four_wheel_struct(params, state, inputs, rear + front, psi_ref, rate)
    state = _climb_on_top(state, inputs, params, tick, pitch_ref)
    return state, TraverseOutput(front, rear, struct, TraversePhase.CLIMB, False, pitch_ref)


def _climb_shear(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, ramp: float
) -> tuple[float, float]:
    """CLIMB's shear reference and rate: its ramp, or scheduled on the pitch once that asks for less."""
    scheduled = four_wheel_psi_rad(params.model, max(0.0, inputs.pitch_rad), params.climb_fraction)
    on_ramp = ramp < state.ramp_duration_s
    ramp_psi, ramp_rate = (
        su.ramp_rad(state.psi_hold_rad, state.psi_to_rad, ramp, state.ramp_duration_s) if on_ramp else (0.0, 0.0)
    )
    if on_ramp and ramp_psi <= scheduled:
        # The CoG forward to just behind the front axle: the rear pair unloaded to ~20 % of the weight.
        return ramp_psi, ramp_rate
    # The pitch falls as the rear climbs, which brings the CoG forward over the axles: the shear is
    # scheduled on the gyro's pitch to keep it at ``climb_fraction`` (short of the front axle).
    # Also while the ramp still runs, once the rear climbs (the pitch falls) before it ends: the ramp
    # went on to the astride shear while the pitch fell, the CoG passed the front axle's and the rear
    # pair flew off the edge's corner (seed 0, run 0, the climb's approach at 0.3 m/s).
    step = params.climb_psi_rate_radps * dt_s
    move = (scheduled - state.psi_ref_rad) * dt_s / params.climb_psi_filter_s
    psi_ref = state.psi_ref_rad + _clip(move, step)
    return psi_ref, (psi_ref - state.psi_ref_rad) / dt_s


def _climb_speed_mps(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, tick: _Tick, pitch_ref: float
) -> tuple[float, bool]:
    """CLIMB's wanted speed, and whether the rear is climbing (the pitch falls)."""
    # Into the face at the contact speed, the climbing speed once the pitch falls (the rear is going
    # up). Both 0.15 m/s by default: 0.1 m/s into the face lowered the rear's contact force in 5 of 6
    # seeds (1.33-1.42 x the static wheel load instead of 1.49-1.78 x) but cost 0.3 s; it matters
    # more when the rear meets the face early (0.05 m position bound: 2.6 x at 0.15 m/s).
    climbing = state.touch_pitch_rad - inputs.pitch_rad > params.climbing_pitch_rad
    wanted = params.climb_speed_mps if climbing else params.climb_contact_speed_mps
    # Faster while the rear tyre is still well short of the face by the mission's distance (its
    # +-2 cm and a margin): the rear lands 3-12 cm from it, 0.15 m/s took up to 0.8 s to get there.
    if not climbing and params.step_face_x_m - params.model.wheel_radius_m - tick.x_m > params.climb_near_gap_m:
        wanted = params.climb_approach_speed_mps
    # Over the corner: once the pitch is down by ``climb_top_drop`` of the astride pitch the rear
    # axle is above the edge and only rolls forward onto the top (its last ~6 cm).
    over = state.touch_pitch_rad - inputs.pitch_rad > params.climb_top_drop * pitch_ref
    if over:
        wanted = params.climb_top_speed_mps
    return wanted, climbing


def _climb_drive(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, tick: _Tick, pitch_ref: float
) -> tuple[TraverseState, float, float]:
    """CLIMB's drive (the state, the rear and the front wheel torques [N m]): a speed PI with a nose guard on
    the rear pair, traction control on the front pair."""
    model = params.model
    r = model.wheel_radius_m
    speed = tick.speed_mps
    wanted, climbing = _climb_speed_mps(state, inputs, params, tick, pitch_ref)
    step = params.climb_accel_mps2 * dt_s
    speed_ref = state.speed_ref_mps + _clip(wanted - state.speed_ref_mps, step)
    error = speed_ref - speed
    # The nose's rise over its resting pitch: a low-pass of the pitch (the touch-down's pitch may be a
    # few tenths of a degree off the resting one, taken while the front still bounced).
    nose_ref = state.nose_ref_rad if math.isfinite(state.nose_ref_rad) else inputs.pitch_rad
    nose_ref += (inputs.pitch_rad - nose_ref) * dt_s / params.climb_nose_ref_s
    lift = inputs.pitch_rad - nose_ref
    state = state._replace(nose_ref_rad=nose_ref)
    guarded = params.climb_nose_guard and not climbing and lift > params.climb_nose_free_rad
    # Not wound up while the nose guard holds the rear's drive back (the robot rolled back meanwhile,
    # the full integral then drove it into the face at 0.55 m/s).
    integral = state.speed_integral_m + (min(0.0, error) if guarded else error) * dt_s
    limit = params.climb_max_torque_nm / params.climb_ki_nm_per_m
    integral = max(-limit, min(limit, integral))
    total = params.speed_kp_nm_per_mps * error + params.climb_ki_nm_per_m * integral
    total = max(-params.climb_max_torque_nm, min(params.climb_max_torque_nm, total))
    rear = total
    if guarded:
        # The nose up before the rear climbs (the front still light, the hand-over's shear not done):
        # the rear's drive lifts it further by reaction (4.8 deg, the front re-landing at 3.6 x with the
        # climb from 1.2 s before the ramp's end, seed 0, run 8). As in TOUCHED_DOWN: the drive fades
        # out and the nose-down torque acts.
        over = lift - params.climb_nose_free_rad
        k_pitch, k_rate, _, _ = params.balancer.gains.at(inputs.psi_rad)
        nose_down = -(k_pitch * lift + k_rate * inputs.pitch_rate_radps)
        rear = rear * max(0.0, 1.0 - over / params.hold_fade_pitch_rad) + nose_down
    low, high = bal.wheel_torque_bounds_nm(model, state.wheel_rate_radps)
    rear = max(low, min(high, rear))
    # Traction control on the front pair: off the step (the nose up while the hand-over's shear still
    # accelerates) or slipping, its wheel spins up far faster than the robot rolls (25 rad/s, seed 0)
    # and lands spinning; its torque is cut by how much it outruns the rear.
    front_speed = r * (state.front_rate_radps + state.psi_rate_radps - inputs.pitch_rate_radps)
    excess = front_speed - max(speed, speed_ref) - params.climb_slip_tolerance_mps
    front = params.climb_front_ratio * total - params.climb_slip_gain_nm_per_mps * max(0.0, excess)
    low, high = bal.wheel_torque_bounds_nm(model, state.front_rate_radps)
    front = max(low, min(high, front))
    return state._replace(speed_ref_mps=speed_ref, speed_integral_m=integral), rear, front


def _climb_on_top(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, tick: _Tick, pitch_ref: float
) -> TraverseState:
    """CLIMB's end: on top for ``on_top_ticks`` in a row, then ON_TOP with both axles held where they are."""
    r = params.model.wheel_radius_m
    # On top: the pitch has come down by most of the astride pitch (relative to the touch-down's, so the
    # gyro's drift over the ~15 s since the lift does not count) and stopped falling. Or, whatever the
    # pitch says, the rear has rolled ``climb_max_m`` since the touch-down: with 0.9 of an astride pitch
    # 8 mm too high (a trial's height error) the drift left it undetected and the robot drove on over
    # the far end of the step.
    dropped = state.touch_pitch_rad - inputs.pitch_rad > params.on_top_drop * pitch_ref
    still = abs(inputs.pitch_rate_radps) < params.on_top_rate_radps
    rolled_far = tick.x_abs_m - state.hold_rear_x_m > params.climb_max_m
    count = state.on_top_count + 1 if (dropped and still) or rolled_far else 0
    state = state._replace(on_top_count=count)
    if count < params.on_top_ticks:
        return state
    x_front = r * (inputs.wheel_front_rad + inputs.psi_rad - inputs.pitch_rad)
    return state._replace(
        phase=TraversePhase.ON_TOP,
        phase_ticks=0,
        on_top_tick=state.tick,
        hold_rear_x_m=tick.x_abs_m,
        hold_front_x_m=x_front,
        psi_hold_rad=inputs.psi_rad,
        psi_to_rad=four_wheel_psi_rad(params.model, 0.0, 0.5),
        speed_ref_mps=max(0.0, tick.speed_mps),
        speed_integral_m=0.0,
    )


def _on_top(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float, tick: _Tick
) -> tuple[TraverseState, TraverseOutput]:
    # ON_TOP: four wheels on the step, the rear pair just over the edge: both pairs drive on by
    # ``on_top_advance_m`` (the speed PI, torque shared) so the rear tyre rolls off the edge onto the top,
    # then the axles are held; the shear goes back to the CoG midway between the axles; the attitude may use
    # the level ground again.
    r = params.model.wheel_radius_m
    x_abs, speed = tick.x_abs_m, tick.speed_mps
    rear, front = _hold_axles(params, state, inputs, speed)
    elapsed = state.phase_ticks * dt_s
    psi_ref, rate = su.ramp_rad(state.psi_hold_rad, state.psi_to_rad, elapsed, params.level_duration_s)
    advanced = x_abs - state.hold_rear_x_m
    if advanced < params.on_top_advance_m and not state.on_top_held:
        wanted = _clip(params.approach_position_gain_per_s * (params.on_top_advance_m - advanced), 0.2)
        step = params.approach_accel_mps2 * dt_s
        speed_ref = state.speed_ref_mps + _clip(wanted - state.speed_ref_mps, step)
        error = speed_ref - speed
        integral = state.speed_integral_m + error * dt_s
        total = params.speed_kp_nm_per_mps * error + params.speed_ki_nm_per_m * integral
        rear = front = _share(params.model, total, tick.wheel_rate_radps)
        state = state._replace(speed_ref_mps=speed_ref, speed_integral_m=integral)
        levelled = elapsed >= params.level_duration_s  # the shear back midway: both pairs loaded
        if abs(params.on_top_advance_m - advanced) < 0.005 and abs(speed) < params.arrive_speed_mps and levelled:
            x_front = r * (inputs.wheel_front_rad + inputs.psi_rad - inputs.pitch_rad)
            state = state._replace(on_top_held=True, hold_rear_x_m=x_abs, hold_front_x_m=x_front)
    struct = _four_wheel_struct(params, state, inputs, rear + front, psi_ref, rate)
    return state, TraverseOutput(front, rear, struct, TraversePhase.ON_TOP, True, 0.0)


# Each phase's step, PX4-style free functions: (state, inputs, params, dt_s, the tick's odometry) -> (state, output).
_PHASE_STEPS = {
    TraversePhase.APPROACH: _approach,
    TraversePhase.SWING_UP: _swing_up,
    TraversePhase.DRIVE: _drive,
    TraversePhase.LAND: _land,
    TraversePhase.TOUCHED_DOWN: _touched_down,
    TraversePhase.STANCE: _stance,
    TraversePhase.CLIMB: _climb,
    TraversePhase.ON_TOP: _on_top,
}


def _balance_settled(params: TraverseParams, inputs: TraverseInputs) -> bool:
    """On two wheels, near the balance pitch of the measured shear and still: LAND may start. The touch-down
    detector reads a pause in the falling pitch as the step; landing from the rise's pitch overshoot, still
    0.1 rad/s up, it fired 0.1 s before the touch (+8.7 mm of height). Falling it may be faster: LAND lowers
    the pitch anyway."""
    off = inputs.pitch_rad - balance_pitch_rad(params.model, inputs.psi_rad, "rear")
    still = -params.land_settled_fall_radps < inputs.pitch_rate_radps < params.land_settled_rate_radps
    return abs(off) < params.land_settled_rad and still


def _rise_speed_cmd_mps(params: TraverseParams, x_m: float, speed_mps: float, pitch_rad: float) -> float:
    """The balancer's speed command [m/s] while the swing-up rises: DRIVE's, towards ``drive_x_m``, from the
    first lift on, so that the robot is there (or nearly) when the rise ends instead of starting from rest.

    Bounded by the front tyre's clearance from the step's edge: with the front axle r + B sin(pitch) up and
    the edge at the tallest step the lift is for (``rise_clear_margin_m`` below the tyre's bottom at the
    swing-up's target pitch), the tyre touches the edge once its axle is nearer than
    sqrt(r^2 - (r + B sin(pitch) - h)^2) to the face; the axle is held ``rise_face_gap_m`` short of that (the
    mission's face is +-2 cm), with the position taken ``rise_lookahead_s`` ahead at the measured speed: the
    balancer answers a command within a few tenths of a second, and the rise itself creeps forward.
    """
    model = params.model
    r, base = model.wheel_radius_m, model.wheelbase_m
    command = _clip(
        params.rise_position_gain_per_s * (params.drive_x_m - x_m - params.rise_target_lookahead_s * speed_mps),
        params.drive_speed_mps,
    )
    edge_m = base * math.sin(params.swing_up.target_pitch_rad) - params.rise_clear_margin_m
    below_m = r + base * math.sin(pitch_rad) - edge_m  # the front axle's height over the edge
    if below_m < r:
        reach_m = math.sqrt(r**2 - max(0.0, below_m) ** 2)
        limit = params.step_face_x_m - params.rise_face_gap_m - reach_m - base * math.cos(pitch_rad)
        ahead = x_m + params.rise_lookahead_s * max(0.0, speed_mps)
        command = min(command, params.rise_limit_gain_per_s * (limit - ahead))
    return command


def _nose_down_nm(params: TraverseParams, state: TraverseState, inputs: TraverseInputs) -> float:
    """Rear wheel torque [N m] that keeps the front pair on the step during the 2 -> 4 hand-over.

    Why: at the touch-down the CoG is over the rear axle (the balancer held it there), so only a few
    newtons hold the front down, and shearing forward (the only way to load the front pair: statics admit
    no wheel torque that does) accelerates the beam forward, whose reaction lifts the nose. The balancer
    itself cannot stay on: with the pitch held by the step its speed loop runs the rear wheel away. So
    only its pitch and pitch-rate gains act, on the pitch above the touch-down pitch: a rising nose gets a
    backward rear torque, whose reaction on the leg pitches the body down again; the axle holds take the
    steady part.
    """
    k_pitch, k_rate, _, _ = params.balancer.gains.at(inputs.psi_rad)
    lift = inputs.pitch_rad - state.touch_pitch_rad
    return -(k_pitch * lift + k_rate * inputs.pitch_rate_radps)


def _astride_pitch_rad(model: StepperParams, height_m: float) -> float:
    """The pitch [rad] four wheels down imply with the front pair on top of a step ``height_m`` high."""
    return math.asin(max(-1.0, min(1.0, height_m / model.wheelbase_m)))


def four_wheel_psi_rad(model: StepperParams, pitch_rad: float, fraction: float) -> float:
    """The shear [rad] that puts the CoG, four wheels down at beam pitch ``pitch_rad``, ``fraction`` of the
    way (horizontally) from the rear axle (0) to the front axle (1). Bisection over [-0.5 rad, the range]:
    the horizontal offset rises with psi there (the CoG moves forward along the axle line and sinks)."""
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    half = model.wheelbase_m / 2.0

    def excess(psi: float) -> float:
        x, z = cog_in_axle_frame_m(model, psi)
        return (x + half) * c - z * s - fraction * model.wheelbase_m * c

    return root_of_increasing(excess, -0.5, model.struct_range_rad - model.struct_limit_switch_rad)


def _hold_axles(
    params: TraverseParams, state: TraverseState, inputs: TraverseInputs, rear_speed_mps: float
) -> tuple[float, float]:
    """(rear, front) wheel torques [N m] holding each axle at its held odometry position (PD)."""
    model = params.model
    r = model.wheel_radius_m
    x_rear = r * (inputs.wheel_rear_rad + inputs.psi_rad - inputs.pitch_rad)
    x_front = r * (inputs.wheel_front_rad + inputs.psi_rad - inputs.pitch_rad)
    front_speed = r * (state.front_rate_radps + state.psi_rate_radps - inputs.pitch_rate_radps)
    kp, kd = params.hold_kp_nm_per_m, params.hold_kd_nm_per_mps
    rear = -kp * (x_rear - state.hold_rear_x_m) - kd * rear_speed_mps
    front = -kp * (x_front - state.hold_front_x_m) - kd * front_speed
    low, high = bal.wheel_torque_bounds_nm(model, state.wheel_rate_radps)
    f_low, f_high = bal.wheel_torque_bounds_nm(model, state.front_rate_radps)
    return max(low, min(high, rear)), max(f_low, min(f_high, front))
