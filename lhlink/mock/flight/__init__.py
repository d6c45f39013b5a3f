"""The simulated Crazyflie's flight stack, structured as the firmware's.

Setpoints arrive from the commander (low-level CRTP setpoints, priority 2)
or the high-level commander's planner (priority 1); the supervisor's state
machine decides whether motors may run and levels or cuts on a setpoint
timeout; the PID controller (position and velocity at 100 Hz over attitude
and rate at 500 Hz) drives four motors with their limits; a rigid-body
quadrotor model integrates the motion, which the IMU, the Lighthouse deck
and the motion capture all observe.
"""
