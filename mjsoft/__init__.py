"""mjsoft: soft continuum manipulators in MuJoCo, navigated by the magnetic-field-inspired method."""

from mjsoft.arm import Arm, available_arms, load_arm
from mjsoft.errors import MjsoftError

__version__ = "0.1.0"
__all__ = ["Arm", "MjsoftError", "available_arms", "load_arm", "__version__"]
