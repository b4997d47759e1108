"""Constants shared by the scene generator and the ray-casting kernels (no numba here, so the
command line can declare the simulator's options without compiling anything)."""

# primitive types
BOX, CYLINDER, ELLIPSOID = 0, 1, 2

# class codes (mirrors curbside.classes; numba needs plain module constants)
_GROUND, _ROAD, _SIDEWALK, _CURB, _MARKING = 2, 11, 64, 65, 66

# materials (index into the tables in scene.py)
M_NONE, M_ASPHALT, M_CONCRETE, M_CURBSTONE, M_GRASS, M_PAINT, M_WHITE = 0, 1, 2, 3, 4, 5, 6

# section kinds along each side of the road
VERGE, SIDEWALK, JUNCTION, RAMP = 0, 1, 2, 3

# street scalars (index into the ``sc`` array)
SC_HALF_WIDTH, SC_CROSSFALL, SC_SW_SLOPE, SC_TAPER, SC_TERRAIN_SLOPE, SC_UND_AMP, SC_UND_PHASE, \
    SC_SLOPE_BOUND, SC_ZMAX, SC_ZMIN = range(10)
N_SC = 10

