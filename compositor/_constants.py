"""Physical constants, each defined once with its source.

SI units throughout (m, s, kg, rad) unless a name says otherwise.
"""

from __future__ import annotations

import math

#: Standard gravity [m/s^2]. docs/design.md §3 (the paper uses 9.8, EGSR07 §4.2).
GRAVITY_M_S2: float = 9.81

#: Refractive index of water at visible wavelengths (GN06; Garg & Nayar 2004).
WATER_REFRACTIVE_INDEX: float = 1.333

#: Surface tension of water at ~20 °C [N/m] (docs/design.md §7, Rayleigh oscillation frequencies).
WATER_SURFACE_TENSION_N_M: float = 0.0728

#: Density of water [kg/m^3].
WATER_DENSITY_KG_M3: float = 1000.0

#: Density of air at sea level, 15 °C [kg/m^3] (drag of drips and splash droplets).
AIR_DENSITY_KG_M3: float = 1.225

#: Radius of the drops the EGSR07 coefficients were measured with [m] (EGSR07 §4.1).
REFERENCE_DROP_RADIUS_M: float = 1.0e-3

#: Terminal speed of the reference drop, V_T = 200 sqrt(a0 [m]) [m/s] (EGSR07 §4.1 footnote §).
REFERENCE_IMPACT_SPEED_M_S: float = 200.0 * math.sqrt(REFERENCE_DROP_RADIUS_M)

#: Marshall & Palmer (1948) intercept N0 [m^-3 mm^-1] (docs/design.md §7).
MARSHALL_PALMER_N0_PER_M3_MM: float = 8000.0

#: Marshall & Palmer slope Lambda = 4.1 R^-0.21 [mm^-1], R in mm/h (docs/design.md §7).
MARSHALL_PALMER_LAMBDA_COEFF_PER_MM: float = 4.1
MARSHALL_PALMER_LAMBDA_EXPONENT: float = -0.21

#: Atlas, Srivastava & Sekhon (1973) fall speed v(D) = A - B exp(-C D), D in mm [m/s].
ATLAS_A_M_S: float = 9.65
ATLAS_B_M_S: float = 10.3
ATLAS_C_PER_MM: float = 0.6

#: Width of the azimuth sector the EGSR07 counts were fitted in [deg] (EGSR07 §5.2).
SPLASH_SECTOR_DEG: float = 20.0

#: Default azimuth sub-bin used when sampling splashes [deg] (EGSR07 §6.1: "we set 5°").
SPLASH_SUBBIN_DEG: float = 5.0

#: Largest measured inclination [deg]; above it splashes fade (EGSR07 §4.3).
SPLASH_MAX_MEASURED_INCLINATION_DEG: float = 50.0

#: Inclination above which the sampler's splash count reaches zero [deg]. EGSR07 §4.3 only
#: says splashes above 50° are "not visually prominent"; rainify fades the droplet count
#: (mean and spread) smoothly as cos^2 between 50° and this angle (grazing incidence).
SPLASH_FADE_END_INCLINATION_DEG: float = 90.0

#: Median splash-droplet radius as a fraction of the impacting drop's radius. EGSR07 §3.2
#: does not model droplet sizes; Stow & Stainer (1977) and EGSR07 §3.3 state that secondary
#: droplets are much smaller than the drop and their mean size grows with the drop radius.
#: Assumption: median 0.1 a0 (0.1 mm for the 1 mm reference drop).
SPLASH_DROPLET_MEDIAN_RADIUS_RATIO: float = 0.1

#: Log-normal shape (standard deviation of ln r) of splash-droplet radii (assumption, see
#: SPLASH_DROPLET_MEDIAN_RADIUS_RATIO): 0.5 puts 95 % of droplets within 0.37x-2.7x the median.
SPLASH_DROPLET_LOG_SIGMA: float = 0.5
