"""A closed-loop rig for the stepper's firmware core against StepperMujoco, in one process, no CAN.

The plant's physics (plant_sim.stepper.mujoco_sim) is read through the plant's own sensor models
(plant_sim.common.sensors: 16-bit encoder counters, gyro with bias, drift and noise from one seeded Generator),
and the firmware core (attitude + balancer) sees only those numbers, as it would behind the CAN node.
Ground truth is recorded for the assertions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from firmware.stepper.core import attitude as att
from firmware.stepper.core import balancer as bal
from firmware.stepper.core.params import NOMINAL, WheelPair, balance_pitch_rad, unwrap_delta
from plant_sim.common.sensors import EncoderModel, GyroModel
from plant_sim.stepper.model import Terrain
from plant_sim.stepper.mujoco_sim import StepperMujoco

DT_S = 0.001
FLAT = Terrain(step_height_m=0.0)
WHEEL_ENCODER = EncoderModel(counts_per_rev=NOMINAL.wheel_counts_per_rev)
STRUCT_ENCODER = EncoderModel(counts_per_rev=NOMINAL.struct_counts_per_rev)
GYRO = GyroModel(noise_std_radps=0.003, bias_radps=0.01, bias_drift_radps_per_sqrt_s=0.001)  # the plant's


def stand_on(plant: StepperMujoco, on: WheelPair, psi_rad: float, pitch_offset_rad: float = 0.0) -> None:
    """Pose the robot on its ``on`` wheels at shear ``psi_rad`` and its balance pitch (plus an offset),
    at rest, the rolling axle 0.1 mm into the floor (the tyres' static sink)."""
    plant.reset(psi_rad=psi_rad)
    model, data, body = plant.model, plant.data, plant.body
    pitch = balance_pitch_rad(NOMINAL, psi_rad, on) + pitch_offset_rad
    half = body.wheelbase_m / 2.0 * (1.0 if on == "rear" else -1.0)
    # The beam origin relative to the rolling axle, in the beam frame, turned by the pitch into the world.
    a, b = half + body.leg_length_m * math.sin(psi_rad), body.leg_length_m * math.cos(psi_rad)
    wx, wz = a * math.cos(pitch) - b * math.sin(pitch), a * math.sin(pitch) + b * math.cos(pitch)

    def qadr(name: str) -> tuple[int, int]:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        return int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])

    r = body.wheel_radius_m
    data.qpos[qadr("x")[0]] = wx
    data.qpos[qadr("z")[0]] = (r - 1e-4 + wz) - (r + body.leg_length_m)
    data.qpos[qadr("pitch")[0]] = pitch
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)


@dataclass
class Rig:
    """Physics, sensors and the firmware core balancing on ``on``."""

    on: WheelPair = "rear"
    psi_rad: float = -0.14  # 27 deg nose up on the rear wheels: the front wheel 0.14 m up
    seed: int = 0
    bias_error_radps: float = 0.0005  # what the standstill before the lift left of the bias
    balancer: bal.BalancerParams | None = None
    plant: StepperMujoco = field(init=False)

    def __post_init__(self) -> None:
        self.plant = StepperMujoco(terrain=FLAT)
        stand_on(self.plant, self.on, self.psi_rad)
        self.rng = np.random.default_rng(self.seed)
        self.gyro_bias = GYRO.bias_radps
        self.params = self.balancer or bal.balancer_params(self.on)
        s = self.plant.state()
        self.attitude = att.initial_attitude(s.pitch_rad, self.gyro_bias + self.bias_error_radps)
        self.att_params = att.AttitudeParams()
        self.state = bal.initial_balancer()
        self.counts = self._counts()
        self.angles = (0.0, 0.0)  # unwrapped from the counts at the start
        self.start_counts = self.counts
        self.psi_ref_rad = self.psi_rad
        self.log: list[tuple[float, ...]] = []
        self.saturated_ticks = 0

    def _counts(self) -> tuple[int, int]:
        s = self.plant.state()
        wheel = s.wheel_rear_rad if self.on == "rear" else s.wheel_front_rad
        return WHEEL_ENCODER.counts(wheel), STRUCT_ENCODER.counts(s.psi_rad)

    def tick(self, speed_cmd_mps: float = 0.0) -> None:
        plant = self.plant
        s = plant.state()
        gyro, _ = GYRO.measure(s.pitch_rate_radps, self.gyro_bias, self.rng)
        self.gyro_bias = GYRO.next_bias(self.gyro_bias, DT_S, self.rng)
        counts = self._counts()
        d_wheel, d_psi = (unwrap_delta(c, last) for c, last in zip(counts, self.counts, strict=True))
        self.counts = counts
        self.angles = (
            self.angles[0] + d_wheel * NOMINAL.wheel_rad_per_count,
            self.angles[1] + d_psi * NOMINAL.struct_rad_per_count,
        )
        self.attitude = att.attitude_step(self.attitude, att.AttitudeInputs(gyro, False, False), self.att_params, DT_S)
        # The structure encoder is homed at psi = 0; the start pose's counts give the absolute angle.
        psi_abs = self.angles[1] + absolute_shear_rad(self.start_counts[1])
        inputs = bal.BalancerInputs(
            pitch_rad=self.attitude.pitch_rad,
            pitch_rate_radps=gyro - self.attitude.bias_radps,
            wheel_rad=self.angles[0],
            psi_rad=psi_abs,
            psi_ref_rad=self.psi_ref_rad,
            speed_cmd_mps=speed_cmd_mps,
        )
        self.state, out = bal.balancer_step(self.state, inputs, self.params, DT_S)
        self.saturated_ticks += out.wheel_saturated
        plant.step(out.front_nm, out.rear_nm, out.struct_nm, DT_S)
        forces = plant.contact_forces()
        s = plant.state()
        other = forces.front_n if self.on == "rear" else forces.rear_n
        axle_x = plant.axle_position_m(self.on)[0]
        self.log.append(
            (
                plant.time_s,
                s.pitch_rad - self.state.pitch0_rad,
                s.psi_rad,
                axle_x,
                s.vx_mps,
                out.rear_nm + out.front_nm,
                out.struct_nm,
                float(forces.body_contact),
                other,
                s.pitch_rad,
            )
        )

    def run(self, seconds: float, speed_cmd_mps: float = 0.0) -> np.ndarray:
        for _ in range(round(seconds / DT_S)):
            self.tick(speed_cmd_mps)
        return self.array()

    def array(self) -> np.ndarray:
        """Columns: t, pitch error to the balance pitch, psi, rolling axle x, beam vx, wheel torque,
        structure torque, body contact, the lifted wheel's normal force, pitch."""
        return np.array(self.log)


def absolute_shear_rad(start_counts: int) -> float:
    """The absolute shear [rad] of a structure counter reading (homed at psi = 0, within +-115 deg)."""
    signed = (start_counts + 32768) % 65536 - 32768
    return signed * NOMINAL.struct_rad_per_count
