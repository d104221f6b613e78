"""SI <-> LAMMPS `units micro` (um, picogram, us). Scene files are SI; only decks use micro."""

METRE = 1e6          # um per m
SECOND = 1e6         # us per s
KG = 1e15            # pg per kg

LENGTH = METRE
TIME = SECOND
VELOCITY = LENGTH / TIME                   # m/s -> um/us (= 1)
ACCELERATION = LENGTH / TIME**2            # m/s^2 -> um/us^2
DENSITY = KG / LENGTH**3                   # kg/m^3 -> pg/um^3
VISCOSITY = KG / (LENGTH * TIME)           # Pa s -> pg/(um us)
FORCE = KG * LENGTH / TIME**2              # N -> pg um/us^2 (= nN)


def to_micro(value: float, quantity: float) -> float:
    return value * quantity


def from_micro(value: float, quantity: float) -> float:
    return value / quantity
