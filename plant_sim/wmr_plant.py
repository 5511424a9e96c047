"""The wmr plant as the robot's I/O nodes see it: physics, sensors, motor driver, and its CAN frames.

:class:`WmrPlant` is deterministic for a seed: one ``numpy`` Generator drives the gyro noise and the
input disturbance (eq. 9), nothing else draws random numbers. Per tick k it

1. reports the sensors of the state at t_k (WMR_WHEEL_ENC, GYRO, then PLANT_TICK, which closes the
   sample; counters = k mod 16), plus the cyclic WMR_DRV_STATUS and heartbeats,
2. takes the firmware's WMR_WHEEL_CMD for tick k (counter k mod 16; others are stale and ignored),
3. applies it through the motor driver (torque limit, Enable, watchdog) plus the disturbance nu held
   over the period, and integrates the physics with RK4 sub-steps to t_(k+1).

Ground truth (pose, velocities, caster angle) is recorded per tick for metrics; it never goes onto the bus.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import can
import numpy as np

from plant_sim.can_node import CommandChecks, plant_heartbeats
from plant_sim.disturbance import TorqueNoise
from plant_sim.sensors import EncoderModel, GyroModel
from plant_sim.wmr_physics import WmrBody, WmrState, rk4_step
from protocol.codec import Codec, FrameEncoder
from protocol.dbc import protocol_hash16


class Physics(Protocol):
    """What the plant needs of a physics engine: the analytic model or MuJoCo (``wmr-mj``)."""

    def reset(self, state: WmrState) -> None: ...

    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None: ...

    def state(self) -> WmrState: ...


class AnalyticPhysics:
    """Eq. (5) with RK4 (plant_sim.wmr_physics)."""

    def __init__(self, body: WmrBody) -> None:
        self.body = body
        self._state = WmrState()

    def reset(self, state: WmrState) -> None:
        self._state = state

    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None:
        self._state = rk4_step(self._state, tau_r_nm, tau_l_nm, dt_s, self.body)

    def state(self) -> WmrState:
        return self._state


DRV_DISABLED, DRV_ENABLED, DRV_FAULT = 0, 1, 2


@dataclass(frozen=True)
class MotorDriver:
    """The wheel motor driver: what it does with the commands it receives."""

    torque_limit_nm: float = 10.0
    watchdog_s: float = 0.02  # no valid command for this long: torque zero, FaultCmdTimeout


@dataclass(frozen=True)
class WmrPlantConfig:
    body: WmrBody = field(default_factory=WmrBody)
    encoder: EncoderModel = field(default_factory=EncoderModel)
    gyro: GyroModel = field(default_factory=GyroModel)
    noise: TorqueNoise = field(default_factory=TorqueNoise)
    driver: MotorDriver = field(default_factory=MotorDriver)
    initial: WmrState = field(default_factory=WmrState)
    period_s: float = 0.001
    substeps: int = 1  # physics steps per control period
    seed: int = 0
    lockstep: bool = True

    def __post_init__(self) -> None:
        if self.substeps < 1 or not self.period_s > 0:
            raise ValueError("the control period must be a whole, positive number of physics steps")


class WmrPlant(CommandChecks):
    """Physics + sensors + motor driver of one wmr, speaking CAN frames."""

    def __init__(self, config: WmrPlantConfig, physics: Physics | None = None) -> None:
        self.config = config
        self.physics = physics if physics is not None else AnalyticPhysics(config.body)
        self.physics.reset(config.initial)
        self.codec = Codec()
        self.encoder = FrameEncoder(self.codec)
        self.rng = np.random.default_rng(config.seed)
        self.state = self.physics.state()
        self.gyro_bias = config.gyro.bias_radps
        self.tick = 0
        self.command = (False, 0.0, 0.0)  # enable, tau_r, tau_l as last received
        self.last_command_tick: int | None = None
        self.fault_cmd_timeout = False
        self.fault_cmd_e2e = False
        self.stale_commands = 0
        self.bad_commands = 0
        # Per tick: (tick, x, y, theta, v, w, beta, tau_applied_r, tau_applied_l, nu_r, nu_l).
        self.truth: list[tuple] = []
        self._cmd_id = self.codec.frame("WMR_WHEEL_CMD").frame_id
        self._hb_every = max(1, round(0.1 / config.period_s))
        self._status_every = max(1, round(0.02 / config.period_s))
        self._hash = protocol_hash16()

    # -- 1. sensors ---------------------------------------------------------------------------------

    def sensor_frames(self) -> list[can.Message]:
        """The frames of tick ``self.tick``: encoders, gyro, then PLANT_TICK; cyclic frames after."""
        cfg, s, k = self.config, self.state, self.tick
        counter = k % 16
        gyro_value, saturated = cfg.gyro.measure(s.w_radps, self.gyro_bias, self.rng)
        frames = [
            self.encoder.message(
                "WMR_WHEEL_ENC",
                {"EncLeft_cnt": cfg.encoder.counts(s.phi_l_rad), "EncRight_cnt": cfg.encoder.counts(s.phi_r_rad)},
                counter=counter,
            ),
            self.encoder.message(
                "GYRO",
                {"GyroValid": 1, "GyroSaturated": int(saturated), "GyroRate_radps": gyro_value},
                counter=counter,
            ),
            self.encoder.message("PLANT_TICK", {"Lockstep": int(cfg.lockstep), "Tick": k}, counter=counter),
        ]
        if k % self._status_every == 0:
            frames.append(self._status_frame())
        if k % self._hb_every == 0:
            frames.extend(self._heartbeats())
        return frames

    def _status_frame(self) -> can.Message:
        enable, _, _ = self.command
        tau_r, tau_l = self.applied_torques()
        state = DRV_FAULT if self.fault_cmd_timeout else (DRV_ENABLED if enable else DRV_DISABLED)
        return self.encoder.message(
            "WMR_DRV_STATUS",
            {
                "DrvState": state,
                "FaultOverCurrent": 0,
                "FaultOverTemp": 0,
                "FaultUnderVoltage": 0,
                "FaultCmdTimeout": int(self.fault_cmd_timeout),
                "FaultCmdE2E": int(self.fault_cmd_e2e),
                "FaultEncoder": 0,
                "BusVoltage_V": 24.0,
                "DriverTemp_degC": 35,
                "AppliedTorqueLeft_Nm": max(-16.384, min(16.376, round(tau_l / 0.008) * 0.008)),
                "AppliedTorqueRight_Nm": max(-16.384, min(16.376, round(tau_r / 0.008) * 0.008)),
            },
        )

    def _heartbeats(self) -> list[can.Message]:
        return plant_heartbeats(self.encoder, self.tick, self.config.period_s, self._hash)

    # -- 2. commands --------------------------------------------------------------------------------

    def take_command(self, message: can.Message) -> bool:
        """Apply a WMR_WHEEL_CMD if it is valid and answers this tick; True when it did."""
        frame = self._checked_command(message)
        if frame is None:
            return False
        values = frame.values
        self.command = (bool(values["Enable"]), values["TorqueRight_Nm"], values["TorqueLeft_Nm"])
        self.last_command_tick = self.tick
        self.fault_cmd_timeout = False
        self.fault_cmd_e2e = False
        return True

    def applied_torques(self) -> tuple[float, float]:
        """Motor torques the driver applies now: zero when disabled or timed out, else clipped."""
        enable, tau_r, tau_l = self.command
        if not enable or self.fault_cmd_timeout:
            return 0.0, 0.0
        limit = self.config.driver.torque_limit_nm
        return max(-limit, min(limit, tau_r)), max(-limit, min(limit, tau_l))

    # -- 3. physics -----------------------------------------------------------------------------------

    def advance(self) -> None:
        """Integrate to the next tick with the command in force (watchdog checked first)."""
        cfg = self.config
        last = self.last_command_tick
        if last is None or (self.tick - last) * cfg.period_s > cfg.driver.watchdog_s:
            self.fault_cmd_timeout = last is not None or self.tick * cfg.period_s > cfg.driver.watchdog_s
        tau_r, tau_l = self.applied_torques()
        nu_r, nu_l = cfg.noise.sample(self.rng)
        s = self.state
        self.truth.append(
            (self.tick, s.x_m, s.y_m, s.theta_rad, s.v_mps, s.w_radps, s.beta_rad, tau_r, tau_l, nu_r, nu_l)
        )
        dt = cfg.period_s / cfg.substeps
        for _ in range(cfg.substeps):
            self.physics.step(tau_r + nu_r, tau_l + nu_l, dt)
        s = self.physics.state()
        # The sum is finite when every value is (it may overflow for finite ones: then look at each).
        if not math.isfinite(sum(s)) and not all(math.isfinite(value) for value in s):
            raise FloatingPointError(f"plant state diverged at tick {self.tick}: {s}")
        self.state = s
        self.gyro_bias = cfg.gyro.next_bias(self.gyro_bias, cfg.period_s, self.rng)
        self.tick += 1
