"""Vehicle models: compiled functions of the fleet's arrays (axis, agent) in
:mod:`flotilla.vehicles.auv3dof` (eq. 41), and the paper's vehicle constants here (plain
Python, so that reading a scenario loads no compiled code)."""

#: Paper values (section 6). Units: kg, kg, kg m^2.
PAPER_MASS = (215.0, 215.0, 80.0)
#: Linear damping [N s/m, N s/m, N m s/rad].
PAPER_DAMPING_LINEAR = (100.0, 200.0, 50.0)
#: Quadratic damping [N s^2/m^2, N s^2/m^2, N m s^2/rad^2].
PAPER_DAMPING_QUADRATIC = (100.0, 300.0, 50.0)
#: Default radius of the disc that contains the hull, m (``[vehicle] radius``): about half the
#: length of a torpedo AUV of the paper's size class (a 215 kg model: REMUS 600-class vehicles
#: are about 3.25 m long and 240 kg in air in their basic configuration, Hydroid's data).
HULL_RADIUS = 1.6
