"""Motion: robot profiles, the robot in the world, Pinocchio IK, OMPL planning, execution and the staged place.

Modules: `profiles` (robots/*.toml -> RobotProfile), `robot` (Kinematics, Robot), `ik`,
`planning`, `execution`, `place`, `views` (does the robot hide the workspace from the camera).
"""
