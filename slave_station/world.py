"""The slave's physical world: the robot (M_s, B_s) in contact with the environment (M_e, B_e, K_e).

Robot and environment move together (eq. 2, contact maintained):
    (M_s + M_e) a + (B_s + B_e) v + K_e x = u_s
and the end-effector force sensor measures the environment's reaction,
    f_e = M_e a + B_e v + K_e x.
"""

from __future__ import annotations

from hil.plant import CoupledBody, Impedance, WorldSample


class RobotEnvironmentWorld(CoupledBody):
    """Slave robot in permanent contact with a mass-damper-spring environment."""

    def __init__(self, robot: Impedance, environment: Impedance) -> None:
        super().__init__(robot, environment)
        self.robot = robot
        self.environment = environment

    def sense(self) -> WorldSample:
        b, env = self.body, self.environment
        f_e = env.mass_kg * self.acceleration() + env.damping_nspm * b.velocity_mps + env.stiffness_npm * b.position_m
        return WorldSample(self.time_s, b.position_m, b.velocity_mps, f_e)
