"""Everything around the ship (floor 2).

References, disturbances, current, wind, waves, sensors and thrusters.
"""
