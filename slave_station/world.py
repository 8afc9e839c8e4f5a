"""The slave's physical world: the robot (M_s, B_s) in contact with the environment (M_e, B_e, K_e).

Robot and environment move together (eq. 2, contact maintained):
    (M_s + M_e) a + (B_s + B_e) v + K_e x = u_s
and the end-effector force sensor measures the environment's reaction,
    f_e = M_e a + B_e v + K_e x.
"""

from __future__ import annotations

from hil.plant import Impedance, MassSpringDamper, WorldSample


class RobotEnvironmentWorld:
    """Slave robot in permanent contact with a mass-damper-spring environment."""

    def __init__(self, robot: Impedance, environment: Impedance) -> None:
        self.robot = robot
        self.environment = environment
        self._body = MassSpringDamper(
            robot.mass_kg + environment.mass_kg,
            robot.damping_nspm + environment.damping_nspm,
            robot.stiffness_npm + environment.stiffness_npm,
        )
        self._time_s = 0.0
        self._actuator_n = 0.0

    @property
    def time_s(self) -> float:
        return self._time_s

    def advance(self, actuator_force_n: float, dt_s: float) -> None:
        self._actuator_n = actuator_force_n
        self._body.advance(actuator_force_n, dt_s)
        self._time_s += dt_s

    def sense(self) -> WorldSample:
        b = self._body
        env = self.environment
        accel = b.acceleration(self._actuator_n)
        f_e = env.mass_kg * accel + env.damping_nspm * b.velocity_mps + env.stiffness_npm * b.position_m
        return WorldSample(self._time_s, b.position_m, b.velocity_mps, f_e)
