"""SI <-> LAMMPS `units micro` (um, picogram, us). Scene files are SI; only decks use micro."""

LENGTH = 1e6          # um per m
TIME = 1e6            # us per s
KG = 1e15              # pg per kg

VELOCITY = LENGTH / TIME                   # m/s -> um/us (= 1)
ACCELERATION = LENGTH / TIME**2            # m/s^2 -> um/us^2
DENSITY = KG / LENGTH**3                   # kg/m^3 -> pg/um^3
VISCOSITY = KG / (LENGTH * TIME)           # Pa s -> pg/(um us)
FORCE = KG * LENGTH / TIME**2              # N -> pg um/us^2 (= nN)
