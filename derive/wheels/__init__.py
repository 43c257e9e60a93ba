"""Wheeled mobile robots from their list of wheels (Campion, Bastin, d'Andrea-Novel 1996).

Campion G., Bastin G., d'Andrea-Novel B., "Structural properties and classification of
kinematic and dynamic models of wheeled mobile robots", IEEE Trans. Robotics and
Automation 12(1), 1996 (also the Springer Handbook of Robotics, "Wheeled robots"). Every
wheel is fixed, centred steerable, off-centred steerable (caster) or Swedish; a robot file
lists them (``[[wheel]]``, :mod:`derive.wheels.spec`); :mod:`derive.wheels.theory` derives
the constraint matrices J1, C1, J2, C2, the degrees of mobility and steerability, the
class and the posture kinematic model; :mod:`derive.wheels.dynamics` the configuration
dynamic model projected on the admissible motions (S^T M S, as the paper's eq. (10));
:mod:`derive.wheels.export` the files ``--robot NAME --out DIR`` writes and the runtime reads;
:mod:`derive.wheels.control` a car-like (1,1) robot's tracking law and its Lyapunov claims;
:mod:`derive.wheels.urdf` a URDF as a wheel list (steered joints -> steered or caster wheels).
"""

from derive.wheels.spec import WheelListError, is_wheel_list, read_wheeled, wheeled

__all__ = ["WheelListError", "is_wheel_list", "read_wheeled", "wheeled"]
