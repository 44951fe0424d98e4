"""The plant: the arm and its parameters, the actuators, the end stops, the hydraulics, the
servo valves and the sensors; the vector field (8) and the trigonometry it uses.

The rest of the package imports the model from here, never from its modules."""

from ._plant import JOINT_RANGE_DEG as JOINT_RANGE_DEG
from ._plant import SCALABLE as SCALABLE
from ._plant import ActuatorParams as ActuatorParams
from ._plant import ArmParams as ArmParams
from ._plant import EndStops as EndStops
from ._plant import Hydraulics as Hydraulics
from ._plant import Plant as Plant
from ._plant import Sensors as Sensors
from ._plant import Valve as Valve
from ._plant import acceleration as acceleration
from ._plant import area_ratio as area_ratio
from ._plant import chamber_start as chamber_start
from ._plant import check_rod as check_rod
from ._plant import check_scale as check_scale
from ._plant import check_supply as check_supply
from ._plant import contact_torque as contact_torque
from ._plant import coriolis as coriolis
from ._plant import current_for_drive as current_for_drive
from ._plant import cylinder_length as cylinder_length
from ._plant import force_arm as force_arm
from ._plant import friction as friction
from ._plant import gravity as gravity
from ._plant import has_chambers as has_chambers
from ._plant import inertia as inertia
from ._plant import joint_range_error as joint_range_error
from ._plant import kinetic_energy as kinetic_energy
from ._plant import model_torque as model_torque
from ._plant import plant_to_dict as plant_to_dict
from ._plant import read_pressure as read_pressure
from ._plant import scale_plant as scale_plant
from ._plant import vector_field as vector_field
