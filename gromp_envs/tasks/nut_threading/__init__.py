"""Nut threading: an M20 x 2.5 hex nut screwed onto an M20 bolt fixed vertically.

The threads are real contact geometry, not a joint: the bolt carries a continuous external thread
ridge and the nut an internal one, each made of capsules whose axes are chords of a right-handed
helix of the ISO coarse lead (2.5 mm). The nut's ridge is interrupted (by default 8 teeth per
turn, one chord in three) to keep the contact count and the cost of a fully engaged nut low; it
still sits between two turns of the bolt ridge all around and over the whole nut height. So the
nut moves along the bolt only by turning (2.5 mm per turn), a straight push stops on the first
thread, a nut tilted by 4 degrees or more jams on the thread start instead of going on (held
stiffly, it still catches at 3 degrees), and a threaded nut resists a straight pull.

Why capsules and not MuJoCo's ``mujoco.sdf.nut`` / ``mujoco.sdf.bolt`` plugins: those SDFs are
written in absolute units with a hard-coded lead of 1/12 m (83 mm), a 1 m hexagon and a 1 m
shank; only ``radius`` is configurable and SDF geoms take no scale (a mesh ``scale`` changes only
the rendered marching-cubes mesh). With ``radius=0.01`` the thread profile (up to 42 mm deep) is
deeper than the bolt is thick and the metre-sized head stays, so an M20-sized nut falls through
or is ejected; even at their own scale they run below 1000 steps/s. Native mesh SDFs (``needsdf``
octrees) of a true M20 profile take seconds to compile and their sampled SDF-SDF contacts let the
nut wobble by several degrees and skip threads. Capsule pairs use exact analytic collisions, so
the thread flanks are hard, deterministic and fast (thousands of steps per second).

Conventions: the bolt frame ``b`` has z along the thread axis (up), origin at the bottom of the
bolt head; the nut (body ``object``) has z along its axis, origin at its centre. A positive
*turn* tightens the nut (clockwise seen from above, i.e. negative rotation about bolt +z).

The task is a package: :mod:`~gromp_envs.tasks.nut_threading.geometry` (the thread model and
the MJCF of the bolt and the nut), :mod:`~gromp_envs.tasks.nut_threading.tracker` (engagement,
the thread tracker and the lift test) and :mod:`~gromp_envs.tasks.nut_threading.env` (the env).
Every public name is re-exported here.
"""

from gromp_envs.tasks.nut_threading.env import NutThreadingEnv
from gromp_envs.tasks.nut_threading.geometry import (
    BOLT_BODY,
    BOLT_XML,
    M20,
    NUT_BODY,
    NUT_BOLT_XML,
    NUT_XML,
    ThreadGeometry,
    add_thread_geoms,
    helix_polyline,
    nut_bolt_spec,
)
from gromp_envs.tasks.nut_threading.tracker import (
    LiftResult,
    ThreadState,
    ThreadTracker,
    lift_test,
    nut_tilt,
    thread_engagement,
    turn_about_axis,
)

__all__ = [
    "BOLT_BODY",
    "BOLT_XML",
    "M20",
    "NUT_BODY",
    "NUT_BOLT_XML",
    "NUT_XML",
    "LiftResult",
    "NutThreadingEnv",
    "ThreadGeometry",
    "ThreadState",
    "ThreadTracker",
    "add_thread_geoms",
    "helix_polyline",
    "lift_test",
    "nut_bolt_spec",
    "nut_tilt",
    "thread_engagement",
    "turn_about_axis",
]
