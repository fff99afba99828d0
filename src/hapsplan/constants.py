"""Physical and geodetic constants, each with its source.

All values are SI. Names carry their unit.
"""

#: WGS-84 semi-major axis [m] (NIMA TR8350.2, Table 3.1).
WGS84_A_M = 6_378_137.0
#: WGS-84 flattening [-] (NIMA TR8350.2, Table 3.1).
WGS84_F = 1.0 / 298.257223563
#: WGS-84 first eccentricity squared [-], e^2 = f (2 - f).
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
#: WGS-84 semi-minor axis [m], b = a (1 - f).
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
#: Earth gravitational parameter for GPS [m^3/s^2] (IS-GPS-200, 20.3.3.4.3).
GPS_MU_M3_S2 = 3.986005e14
#: Earth rotation rate for GPS [rad/s] (IS-GPS-200, 20.3.3.4.3).
OMEGA_EARTH_RAD_S = 7.2921151467e-5
#: Speed of light in vacuum [m/s] (IS-GPS-200, 20.3.4.3).
C_M_S = 299_792_458.0
#: International foot [m] (the unit of NYC Open Data building heights).
FOOT_M = 0.3048
