"""Kinematics: DH forward kinematics, inverse kinematics, trajectories, safety, grasp plans.

Everything inside is SI (metres, radians) in the robot frame (origin at the centre of the
base on the table, z up). Servo degrees appear only through roboeye.profiles converters.
"""
