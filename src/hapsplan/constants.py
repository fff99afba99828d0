"""Physical and geodetic constants, each with its source.

All values are SI. Names carry their unit. References: NIMA TR8350.2 (WGS-84), IS-GPS-200
(GPS), the Galileo OS SIS ICD, BDS-SIS-ICD-B1I and the GLONASS ICD, cited per constant.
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

# --------------------------------------------------------------------------- GNSS orbits
#: Seconds in one GPS (and Galileo, BeiDou) week [s].
WEEK_S = 604_800.0
#: Earth gravitational parameter for Galileo [m^3/s^2] (Galileo OS SIS ICD, 5.1.1).
GAL_MU_M3_S2 = 3.986004418e14
#: Earth rotation rate for Galileo [rad/s] (Galileo OS SIS ICD, 5.1.1).
GAL_OMEGA_EARTH_RAD_S = 7.2921151467e-5
#: Earth gravitational parameter for BeiDou, CGCS2000 [m^3/s^2] (BDS-SIS-ICD-B1I 3.0, 5.2.4.10).
BDS_MU_M3_S2 = 3.986004418e14
#: Earth rotation rate for BeiDou, CGCS2000 [rad/s] (BDS-SIS-ICD-B1I 3.0, 5.2.4.10).
BDS_OMEGA_EARTH_RAD_S = 7.2921150e-5
#: GPST - BDT [s]: BDT started at 2006-01-01 00:00:00 UTC, when GPST - UTC was 14 s
#: (BDS-SIS-ICD-B1I 3.0, 4.1.1 / 5.2.4.10).
GPST_MINUS_BDT_S = 14.0
#: GPS week number of the BDT week-0 start (2006-01-01) [-] (BDS-SIS-ICD-B1I 3.0, 5.2.4.10).
BDT_WEEK0_IN_GPS_WEEKS = 1356
#: Earth gravitational parameter for GLONASS, PZ-90 [m^3/s^2] (GLONASS ICD ed. 5.1, 2008, 3.1.3).
GLO_MU_M3_S2 = 3.986004418e14
#: Earth rotation rate for GLONASS, PZ-90 [rad/s] (GLONASS ICD ed. 5.1, 2008, 3.1.3).
GLO_OMEGA_EARTH_RAD_S = 7.292115e-5
#: PZ-90 equatorial radius [m] (GLONASS ICD ed. 5.1, 2008, 3.1.3).
GLO_A_M = 6_378_136.0
#: PZ-90 second zonal harmonic J2 [-] (GLONASS ICD ed. 5.1, 2008, 3.1.3).
GLO_J2 = 1.08262575e-3
