"""The stepper's gyro balancer (firmware core: attitude + balancer) against the MuJoCo stepper, in process.

The robot starts balanced on two wheels (the other pair lifted to the balance pitch), read through the
plant's sensor models (16-bit encoder counters, gyro with 10 mrad/s bias, its random walk and noise; the
attitude starts with the bias known to 0.5 mrad/s, what a standstill leaves): it holds, drives at a
commanded 0.2 m/s while balancing, and recovers from a push on the beam without tipping or touching down.
Measured (seed 0, rear wheels at psi = -0.14 rad, balance pitch 27.1 deg): hold 5 s within 0.054 deg of
the balance pitch (rms 0.024 deg), 13 mm of walk; driving at 0.2 m/s, 2.8 deg at the ramp's ends, 0.207 m/s
after 3 s; a 3 N s push, 4.7 deg, 0.12 m of travel, back within 1.4 cm, 10.7 N m peak; 10 N s: 87 ticks at
the 15 N m limit, 12.5 deg, upright. The front wheels (psi = 0.30 rad, -20.7 deg) alike within 0.1 deg.

The bounds below are regression pins around these figures, not requirements (2026-12-24,
`pytest tests/integration/test_stepper_balancer_closed_loop.py`).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.integration.stepper_balance_rig import Rig

PITCH_ERR, PSI, AXLE_X, VX, TAU_WHEEL, TAU_STRUCT, BODY, OTHER_N = range(1, 9)

CASES = [("rear", -0.14), ("front", 0.30)]  # rear: 27 deg nose up (front wheel 0.14 m up); front: -21 deg


def assert_balanced(log: np.ndarray, max_pitch_err_deg: float) -> None:
    assert np.degrees(np.abs(log[:, PITCH_ERR]).max()) < max_pitch_err_deg
    assert log[:, BODY].max() == 0.0  # no body contact with the ground
    assert log[:, OTHER_N].max() == 0.0  # the lifted wheel pair never touched down


@pytest.mark.parametrize(("on", "psi_rad"), CASES)
def test_holds_balance_for_5_s(on: str, psi_rad: float) -> None:
    rig = Rig(on=on, psi_rad=psi_rad)
    log = rig.run(5.0)
    assert_balanced(log, 1.0)
    assert abs(log[-1, AXLE_X] - log[0, AXLE_X]) < 0.05  # stays where it was (the bias error walks it a bit)
    assert np.abs(log[:, PSI] - psi_rad).max() < 0.005  # the structure held its shear
    assert rig.saturated_ticks == 0


@pytest.mark.parametrize(("on", "psi_rad"), CASES)
def test_follows_a_velocity_command_while_balancing(on: str, psi_rad: float) -> None:
    rig = Rig(on=on, psi_rad=psi_rad)
    rig.run(0.5)
    log = rig.run(4.0, speed_cmd_mps=0.2)
    assert_balanced(log, 4.0)
    assert log[-1000:, VX].mean() == pytest.approx(0.2, abs=0.015)
    x0 = log[0, AXLE_X]
    assert log[-1, AXLE_X] - x0 == pytest.approx(0.2 * 4.0 - 0.04, abs=0.05)  # 0.4 s of ramp, then 0.2 m/s


@pytest.mark.parametrize("impulse_ns", [3.0, -3.0])
def test_recovers_from_a_push_on_the_rear_wheels(impulse_ns: float) -> None:
    rig = Rig(on="rear", psi_rad=-0.14)
    rig.run(0.5)
    x0 = rig.plant.axle_position_m("rear")[0]
    rig.plant.apply_impulse(impulse_ns)
    log = rig.run(3.0)
    assert_balanced(log, 6.0)
    assert np.degrees(np.abs(log[-500:, PITCH_ERR]).max()) < 0.5  # settled again
    assert abs(log[-1, AXLE_X] - x0) < 0.05  # and driven back to where it was pushed from
    assert np.abs(log[:, TAU_WHEEL]).max() < 15.0  # within the torque limit, with reserve


def test_recovers_from_a_push_on_the_front_wheels() -> None:
    rig = Rig(on="front", psi_rad=0.30)
    rig.run(0.5)
    rig.plant.apply_impulse(-2.5)
    log = rig.run(3.0)
    assert_balanced(log, 6.0)
    assert np.degrees(np.abs(log[-500:, PITCH_ERR]).max()) < 0.5


def test_a_push_that_saturates_the_wheel_motor_is_survived_without_wind_up() -> None:
    """10 N s: the torque sits at its 15 N m limit for ~75 ms; the position error stays bounded, the
    robot stops within its 0.3 m bound of the pushed-from point plus its travel, upright."""
    rig = Rig(on="rear", psi_rad=-0.14)
    rig.run(0.5)
    rig.plant.apply_impulse(10.0)
    log = rig.run(4.0)
    assert rig.saturated_ticks > 20
    assert_balanced(log, 15.0)
    assert np.degrees(np.abs(log[-500:, PITCH_ERR]).max()) < 0.5
    assert abs(log[-1, VX]) < 0.05
