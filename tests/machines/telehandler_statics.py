"""An independent statics calculation of the AUSA T164 on its four wheels, from Table 2 of the paper.

numpy only (no bgc): the 22 bodies' masses and centres of mass as printed in Table 2 (Puras et al.,
Machines 2024, shared/seeds/002; global frame: origin on the ground under the front axle, x forward
towards the load, y left, z up), the fork load replaced by `load_mass` at the load's centre of mass.

The machine stands on four vertical contact forces FL, FR (front wheels, x = 0) and RL, RR (rear
wheels, x = -1.75 m), at the wheel centres' x and y.  The front axle is part of the platform; the
rear axle pivots about a longitudinal axis through y = pivot_y, so the rear group (rear axle, rear
wheels, steering cylinder, steering rods, carriers: Fig. 7) transmits no moment about that axis
to the platform.  Four equations:
    sum of vertical forces          FL + FR + RL + RR = W
    moment about the y axis         sum F_i x_i = sum m_j g x_j
    moment about the x axis         sum F_i y_i = sum m_j g y_j
    rear group about its pivot      RL (y_RL - y_p) + RR (y_RR - y_p) = sum_rear m_j g (y_j - y_p)
make the problem statically determinate (three points carry the platform: two front wheels and the
pivot; the rear axle is a lever on its pivot).  Horizontal tyre forces are zero under gravity alone.
"""
import numpy as np

G = 9.80665

# name: (mass kg, x, y, z m, I1, I2, I3 kg m^2)  -- Table 2, in its order RB1..RB22
TABLE2 = {
    "left_front_wheel": (40.0, 0.000, 0.628, 0.360, 1.0, 1.0, 2.2),
    "right_front_wheel": (40.0, 0.000, -0.628, 0.360, 1.0, 1.0, 2.2),
    "left_rear_wheel": (40.0, -1.750, 0.628, 0.360, 1.0, 1.0, 2.2),
    "right_rear_wheel": (40.0, -1.750, -0.628, 0.360, 1.0, 1.0, 2.2),
    "platform": (2096.0, -1.250, 0.014, 0.710, 121.0, 1032.0, 1085.0),
    "rear_axle": (113.0, -1.741, 0.010, 0.362, 0.8, 12.6, 12.6),
    "boom": (147.0, -0.809, -0.476, 1.130, 37.5, 37.5, 3.0),
    "mobile_boom": (165.0, -0.203, -0.383, 0.927, 76.0, 76.0, 6.4),
    "attachment": (178.0, 0.938, 0.000, 0.102, 2.0, 2.0, 3.5),
    "load": (640.0, 1.177, 0.000, 0.514, 266.0, 266.0, 266.0),
    "lift_cylinder_housing": (25.5, -0.805, -0.476, 0.858, 1.5, 1.5, 0.2),
    "lift_cylinder_piston": (25.5, -0.805, -0.476, 0.858, 1.5, 1.5, 0.2),
    "compensation_cylinder_housing": (9.0, -1.325, -0.476, 1.079, 0.3, 0.3, 0.1),
    "compensation_cylinder_piston": (9.0, -1.325, -0.476, 1.079, 0.3, 0.3, 0.1),
    "flip_cylinder_housing": (14.5, 0.250, -0.260, 0.611, 0.3, 0.3, 0.1),
    "flip_cylinder_piston": (14.5, 0.250, -0.260, 0.611, 0.3, 0.3, 0.1),
    "steering_cylinder_housing": (6.5, -1.872, 0.000, 0.439, 0.3, 0.3, 0.1),
    "steering_cylinder_piston": (6.5, -1.872, 0.000, 0.439, 0.3, 0.3, 0.1),
    "left_steering_rod": (2.0, -1.872, 0.412, 0.439, 0.1, 0.1, 0.1),
    "right_steering_rod": (2.0, -1.872, -0.412, 0.439, 0.1, 0.1, 0.1),
    "left_carrier": (3.0, -1.787, 0.455, 0.450, 0.5, 0.5, 0.2),
    "right_carrier": (3.0, -1.787, -0.455, 0.450, 0.5, 0.5, 0.2),
}

# the bodies that ride on the pivoting rear axle (Fig. 7: axle, knuckles/carriers, steering)
REAR_GROUP = ("left_rear_wheel", "right_rear_wheel", "rear_axle", "steering_cylinder_housing",
              "steering_cylinder_piston", "left_steering_rod", "right_steering_rod",
              "left_carrier", "right_carrier")

# contact points: under the wheel centres
WHEELS = {"FL": (0.000, 0.628), "FR": (0.000, -0.628), "RL": (-1.750, 0.628), "RR": (-1.750, -0.628)}


# the bodies that slide out with the telescopic (mobile) boom
MOBILE_GROUP = ("mobile_boom", "attachment", "load", "flip_cylinder_housing", "flip_cylinder_piston")


def boom_axis():
    """Unit vector of the boom axis in the x-z plane: through the boom's and mobile boom's centres of
    mass (the paper gives no axis; the model makes the same assumption)."""
    d = np.array(TABLE2["mobile_boom"][1:4]) - np.array(TABLE2["boom"][1:4])
    d[1] = 0.0
    return d / np.linalg.norm(d)


# the boom group (rotates with the boom about its pivot; the cylinder pistons lumped with it, as the
# model lumps them) and the attachment group (carried by the head pin, kept level by the loop)
BOOM_GROUP = ("boom", "lift_cylinder_piston", "compensation_cylinder_piston", "mobile_boom",
              "flip_cylinder_housing")
LEVEL_GROUP = ("attachment", "load", "flip_cylinder_piston")


def rotate_xz(v, angle):
    """The (x, z) part of v turned counter-clockwise by angle (rad) in the x-z plane (boom up)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[2], v[1], s * v[0] + c * v[2]])


def bodies(load_mass=640.0, extension=0.0, boom_rotation=0.0, hinge=None, head=None):
    """(names, masses, centres of mass) with the fork load set to load_mass, the mobile group
    slid out by `extension` metres along the boom axis and then the boom turned up by
    `boom_rotation` (rad, from the Table 2 pose) about the pivot `hinge` (x, z): the boom group turns
    with it, the attachment group moves with the head pin `head` (x, z) and stays level.  Pivot and
    head pin are the model's estimates (machines/README.md); the paper gives neither."""
    names = list(TABLE2)
    m = np.array([TABLE2[n][0] for n in names])
    m[names.index("load")] = load_mass
    r = np.array([TABLE2[n][1:4] for n in names])
    for n in MOBILE_GROUP:
        r[names.index(n)] += extension * boom_axis()
    if boom_rotation:
        O = np.array([hinge[0], 0.0, hinge[1]])
        H = np.array([head[0], 0.0, head[1]]) + extension * boom_axis()
        moved = rotate_xz(H - O, boom_rotation) + O - H
        for n in BOOM_GROUP:
            i = names.index(n)
            r[i] = rotate_xz(r[i] - O, boom_rotation) + O
        for n in LEVEL_GROUP:
            r[names.index(n)] += moved
    return names, m, r


def wheel_loads(load_mass=640.0, pivot_y=0.0, extension=0.0, boom_rotation=0.0, hinge=None, head=None):
    """The four vertical contact forces in N, as a dict FL, FR, RL, RR (pose: see bodies)."""
    names, m, r = bodies(load_mass, extension, boom_rotation, hinge, head)
    w = m * G
    rear = np.array([n in REAR_GROUP for n in names])
    order = ("FL", "FR", "RL", "RR")
    xs = np.array([WHEELS[k][0] for k in order])
    ys = np.array([WHEELS[k][1] for k in order])
    A = np.array([np.ones(4), xs, ys, [0, 0, ys[2] - pivot_y, ys[3] - pivot_y]])
    b = np.array([w.sum(), w @ r[:, 0], w @ r[:, 1], w[rear] @ (r[rear, 1] - pivot_y)])
    return dict(zip(order, np.linalg.solve(A, b)))


def tipping_load(extension=0.0, boom_rotation=0.0, hinge=None, head=None):
    """kg on the forks at which the smaller rear wheel load reaches zero (longitudinal tipping
    about the front axle): the wheel loads are linear in the load mass at a fixed pose."""
    rear = lambda mass: min(wheel_loads(mass, extension=extension, boom_rotation=boom_rotation,
                                        hinge=hinge, head=head)[w] for w in ("RL", "RR"))
    r0, r1 = rear(0.0), rear(1000.0)
    return -r0 * 1000.0 / (r1 - r0)
