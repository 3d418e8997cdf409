"""The paper's three planar creatures, with human-, lamp- and cheetah-like sizes and masses."""

from __future__ import annotations

from .creature import Creature, Link

G = 9.81  # m / s^2


def pd_gains(supported_mass: float, lever: float) -> dict:
    """Default PD gains for a joint that carries ``supported_mass`` (kg) at ``lever`` (m).

    kp holds the static load with about 10 degrees of sag, kd damps the carried inertia at
    half of critical damping, and the torque limit leaves three times the load for push-off.
    Used for a freshly drawn rig whose bones carry no gains of their own.
    """
    load = max(supported_mass * G * lever, 1e-3)  # N m
    kp = 6.0 * load  # N m / rad
    inertia = max(supported_mass * lever**2, 1e-6)  # kg m^2
    kd = 2.0 * 0.5 * (kp * inertia) ** 0.5  # N m s / rad
    return {"kp": kp, "kd": kd, "torque_limit": 3.0 * load}


def _leg(side: str, masses: dict, gains: dict) -> list[Link]:
    # The foot runs flat from the ankle (its heel) to the toe and is fatter than the shin
    # (5 cm against 3 cm), so the shin's lower end stays 2 cm above the ground even on a
    # loaded heel that sinks into the soft contact: with only 1 cm, lifting a foot rolled
    # the stance heel enough to put the shin on the ground, and that counts as a fall.
    # The ankle sits 6 cm behind the hip, so that at rest the centre of mass is over the
    # foot and the walker stands by itself; the foot is 26 cm long, heel to toe.
    # The ankle's rotor inertia (armature) keeps the toe out of the ground: MuJoCo sizes the
    # contact force for the joint's inertia, but the implicit step adds timestep * kd to it
    # (see mjcf.py), so on a light foot the force falls short. With 0.02 kg m^2 a
    # push-off sank the toe 6 cm into the ground and search learnt to exploit it; with 0.2
    # about 1 cm (both at 4-ms steps).
    hip, knee, ankle, toe = (0.0, 0.95), (0.0, 0.52), (-0.06, 0.05), (0.20, 0.05)
    return [
        Link(f"thigh_{side}", "torso", hip, knee, 0.05, masses["thigh"],
             joint_range=(-1.6, 0.6), armature=0.02, **gains["hip"]),
        Link(f"shin_{side}", f"thigh_{side}", knee, ankle, 0.03, masses["shin"],
             joint_range=(0.0, 2.4), armature=0.01, **gains["knee"]),
        Link(f"foot_{side}", f"shin_{side}", ankle, toe, 0.05, masses["foot"],
             joint_range=(-0.8, 0.8), armature=0.2, ground_contact_allowed=True,
             **gains["ankle"]),
    ]


def walker() -> Creature:
    """The paper's Figure 3: torso, two thighs, shins and feet; 6 actuators; about 70 kg."""
    masses = {"torso": 40.0, "thigh": 8.0, "shin": 4.0, "foot": 1.0}
    # Open loop, the standing walker is an inverted pendulum on its ankles: the ankles must be
    # stiffer than its gravity torque per radian (m g h, about 650 N m / rad) to stand at all.
    gains = {
        "hip": {"kp": 800.0, "kd": 40.0, "torque_limit": 300.0},
        "knee": {"kp": 900.0, "kd": 40.0, "torque_limit": 300.0},
        "ankle": {"kp": 1000.0, "kd": 30.0, "torque_limit": 250.0},
    }
    torso = Link("torso", None, (0.0, 0.95), (0.0, 1.55), 0.10, masses["torso"])
    return Creature(
        "walker",
        (torso, *_leg("l", masses, gains), *_leg("r", masses, gains)),
        # 2-ms steps: a foot arrives at up to 3 m/s and travels up to v * timestep into the
        # ground before the contact exists (4.8 mm for the walk at 4 ms, 2 mm at 2 ms).
        timestep=0.002,
        fall_pitch=1.0,  # torso leaning past 57 degrees reads as falling, not walking
        fall_height=0.55,  # hips this low is crawling on bent knees, not walking
        description="Planar biped: 7 links, 6 actuators (hips, knees, ankles).",
    )


def luxo() -> Creature:
    """Luxo the hopping lamp: a base, two arm links and a head; 3 actuators; about 2.5 kg."""
    return Creature(
        "luxo",
        (
            Link("base", None, (-0.12, 0.03), (0.12, 0.03), 0.03, 1.2,
                 ground_contact_allowed=True),
            Link("lower_arm", "base", (0.0, 0.06), (0.0, 0.30), 0.02, 0.4,
                 joint_range=(-1.3, 1.3), kp=60.0, kd=3.5, torque_limit=25.0, armature=0.002),
            Link("upper_arm", "lower_arm", (0.0, 0.30), (0.0, 0.54), 0.02, 0.4,
                 joint_range=(-2.6, 2.6), kp=40.0, kd=1.7, torque_limit=15.0, armature=0.002),
            Link("head", "upper_arm", (0.0, 0.54), (0.14, 0.54), 0.045, 0.5,
                 joint_range=(-1.5, 1.5), kp=20.0, kd=0.3, torque_limit=8.0, armature=0.001),
        ),
        # 1.5-ms steps: the base lands at up to 2.6 m/s and travels up to v * timestep into
        # the ground before the contact exists (5.4 mm for the hop at 2 ms, 2.6 at 1.5).
        timestep=0.0015,
        fall_pitch=1.0,  # a base tipped past 57 degrees is tumbling, not hopping
        description="Hopping lamp: base, lower and upper arm, head; 3 actuators.",
    )


def cheetah() -> Creature:
    """A 7-link planar cheetah: torso, back and front thigh, shin and foot; about 40 kg."""
    def limb(prefix, hip, knee, ankle, toe, ranges, gains):
        return [
            Link(f"{prefix}thigh", "torso", hip, knee, 0.046, 4.0, joint_range=ranges[0],
                 armature=0.3, **gains[0]),
            Link(f"{prefix}shin", f"{prefix}thigh", knee, ankle, 0.046, 2.5,
                 joint_range=ranges[1], armature=0.2, **gains[1]),
            Link(f"{prefix}foot", f"{prefix}shin", ankle, toe, 0.046, 1.2,
                 joint_range=ranges[2], armature=0.12, ground_contact_allowed=True,
                 **gains[2]),
        ]

    # Each planar leg stands for a pair of legs, and its torque limits let it push with up to
    # about five times the 40 kg body's weight (1,900 N at a paw half a metre from the hip,
    # 960 N m). With half these gains and limits (before 2026-12-19) the joints sat at their
    # torque limits 3-14 % of the time and the bound's slowest cycle was 1.3-1.9 body lengths
    # (seeds 1-5); with these, 2.0-2.3 on seeds 1-8 at a 1.1-s period (README, The cheetah's
    # bound).
    # kd doubled with kp: the same PD law with every torque doubled. With an eighth of
    # these gains (kp 400 N m / rad at the hip) the best gait found was a 1.4 m/s shuffle
    # whose slowest bound was 0.2 torso lengths; at half of them, half their kd left the
    # stiff legs ringing after each landing: the slowest bound was half as long and the feet
    # slipped 29 % of the distance against 17 % (measured on the earlier, softer ground).
    strong = {"kp": 3200.0, "kd": 96.0, "torque_limit": 960.0}
    medium = {"kp": 2400.0, "kd": 72.0, "torque_limit": 720.0}
    weak = {"kp": 1200.0, "kd": 40.0, "torque_limit": 360.0}
    # The hips reach 63 degrees forward as well as back (the back hip reached 30 before), room
    # for a reaching front leg and a back leg drawn under the body; not measured on its own.
    return Creature(
        "cheetah",
        (
            Link("torso", None, (-0.5, 0.70), (0.6, 0.70), 0.06, 24.0),
            *limb("b", (-0.5, 0.70), (-0.62, 0.45), (-0.45, 0.22), (-0.50, 0.03),
                  ((-1.1, 1.05), (-0.785, 0.785), (-0.4, 0.785)), (strong, medium, weak)),
            *limb("f", (0.5, 0.70), (0.40, 0.47), (0.48, 0.24), (0.52, 0.03),
                  ((-1.1, 0.9), (-1.2, 0.87), (-0.5, 0.5)), (strong, medium, weak)),
        ),
        # Paws that the stiff legs swing into the ground at 5-10 m/s sank 6 cm at 4-ms steps:
        # each step a paw travels v * timestep before the contact exists, and the contact
        # then stopped a foot of 0.005 kg m^2 rotor inertia only a quarter as hard as it
        # asked, because the implicit step adds timestep * kd (0.08 at the ankle, at half
        # today's kd) to the joint's inertia and the contact force is sized without it
        # (mjcf.py). Rotor inertias of about 6 ms * that kd closed the gap; with kd doubled
        # since they are 3 ms * kd, three times what a 1-ms step adds. 1-ms steps, with the
        # bound's recipe holding strikes to about 4 m/s, leave under 5 mm (README, The
        # ground).
        timestep=0.001,
        fall_pitch=1.0,  # the torso pitched past 57 degrees is flipping over
        description="Planar quadruped in side view: 7 links, 6 actuators.",
    )


BUNDLED = {"walker": walker, "luxo": luxo, "cheetah": cheetah}


def bundled(name: str) -> Creature:
    try:
        return BUNDLED[name]()
    except KeyError:
        raise KeyError(f"no bundled creature {name!r}; choose one of {sorted(BUNDLED)}") from None
