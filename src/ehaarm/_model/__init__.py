"""The plant: the arm and its parameters, the actuators, the end stops, the hydraulics, the
servo valves and the sensors; the vector field (8) and the trigonometry it uses.

Units, decided once for the whole package:

- angles in rad, angular velocities in rad/s (scenario demands are written in degrees and
  converted when a scenario is built);
- load pressure p_L in Pa, torques in N m, forces in N, lengths in m, masses in kg,
  inertias in kg m^2;
- valve current u in mA and spool position x_v in mm, so K_sv is in mm/mA and
  a0 in Pa/(mm s). The steady load pressure per mA is K_sv a0 / b0 = 2.2e5 Pa (2.2 bar).

The parameters are split in two: :class:`ArmParams` holds what a user would not know exactly
(masses, lengths, inertias, gravity, cylinder friction); :class:`ActuatorParams` holds the
installation geometry and hydraulic constants that every controller may use. The ANNC only
ever sees an ``ActuatorParams``; the TBC additionally holds a nominal ``ArmParams``.
:class:`EndStops` (the mechanical limits of the joints) and :class:`Hydraulics` (the supply
pressure, beyond the paper's model) belong to the simulated plant only: no controller model
contains them.

The modules, each importing only those above it in this list:

- ``_trig``: sin, cos, and two helpers for batch-last arrays that XLA compiles well on the
  CPU: the joints' stack (:func:`stack_rows`) and a value made once (:func:`materialize`);
- ``_fields``: the parameter classes' array fields;
- ``_actuator``: :class:`ActuatorParams` (Table I), the force arm (4), the cylinder length;
- ``_arm``: :class:`ArmParams` (Table I), the joint ranges, H, C, G of (6)-(7), the friction
  and the equation of motion (5), the joint acceleration of (8);
- ``_end_stops``: :class:`EndStops` and their contact torque;
- ``_valve``: the valve's gain of (8) and (41), and the spool's dynamics (:class:`Valve`);
- ``_sensors``: what a sampled controller reads (:class:`Sensors`);
- ``_hydraulics``: the supply pressure and the chambers beyond (2)-(3) (:class:`Hydraulics`);
- ``_plant``: :class:`Plant`, the vector field (8), the scaling of its parameters.

The rest of the package imports the model from here, never from its modules."""

from ._actuator import ActuatorParams as ActuatorParams
from ._actuator import cylinder_length as cylinder_length
from ._actuator import force_arm as force_arm
from ._arm import JOINT_RANGE_DEG as JOINT_RANGE_DEG
from ._arm import ArmParams as ArmParams
from ._arm import acceleration as acceleration
from ._arm import coriolis as coriolis
from ._arm import friction as friction
from ._arm import gravity as gravity
from ._arm import inertia as inertia
from ._arm import kinetic_energy as kinetic_energy
from ._arm import model_torque as model_torque
from ._end_stops import EndStops as EndStops
from ._end_stops import contact_torque as contact_torque
from ._end_stops import joint_range_error as joint_range_error
from ._end_stops import switched_off_stops as switched_off_stops
from ._hydraulics import PRESSURE_READINGS as PRESSURE_READINGS
from ._hydraulics import STROKE_M as STROKE_M
from ._hydraulics import Hydraulics as Hydraulics
from ._hydraulics import area_ratio as area_ratio
from ._hydraulics import chamber_start as chamber_start
from ._hydraulics import deliverable_speed as deliverable_speed
from ._hydraulics import read_pressure as read_pressure
from ._hydraulics import rod_limit as rod_limit
from ._hydraulics import rod_speed as rod_speed
from ._hydraulics import stroke_position as stroke_position
from ._hydraulics import valve_linearisation as valve_linearisation
from ._plant import SCALABLE as SCALABLE
from ._plant import Plant as Plant
from ._plant import check_scale as check_scale
from ._plant import has_chambers as has_chambers
from ._plant import plant_to_dict as plant_to_dict
from ._plant import scale_plant as scale_plant
from ._plant import vector_field as vector_field
from ._sensors import Sensors as Sensors
from ._trig import materialize as materialize
from ._trig import stack_rows as stack_rows
from ._valve import Valve as Valve
from ._valve import current_for_drive as current_for_drive
