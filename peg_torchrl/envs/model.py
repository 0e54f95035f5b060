"""MJCF of the peg, its compliant wrist and the hole, generated from a :class:`SimTaskConfig`.

The hole is built from primitive boxes only (meshes collide as convex hulls and would
fill the bore): four walls (square) or a polygon of tangent boxes (round), a chamfer of
tilted boxes, top plates and a bottom. The peg hangs from six joints (3 slides, 3 hinges)
whose common rotation centre is the compliance centre; each joint carries a spring-damper
actuator (``ctrl`` = target) and a motor (``ctrl`` = commanded force/torque), so the
impedance law runs inside every ``mj_step``.

Lengths in the MJCF are metres; the helpers here take millimetres.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from dm_control import mjcf

from peg_torchrl.envs.config import SimTaskConfig

MM = 1e-3
#: Joint names in actuator order: x, y, z slides then roll, pitch, yaw hinges.
JOINTS = ("slide_x", "slide_y", "slide_z", "hinge_x", "hinge_y", "hinge_z")
HOLE_PREFIX = "hole_"


def build_mjcf(config: SimTaskConfig) -> mjcf.RootElement:
    """Return the MJCF model for ``config`` (not yet compiled)."""
    g, c = config.geometry, config.contact
    root = mjcf.RootElement(model="peg_in_hole")
    root.compiler.angle = "radian"
    opt = root.option
    opt.timestep = c.timestep_s
    opt.integrator = c.integrator
    opt.solver = "Newton"
    opt.iterations = c.solver_iterations
    opt.tolerance = c.solver_tolerance
    # Convex (cylinder) collisions: the default 1e-6 m tolerance exceeds the micrometre
    # penetrations here and returns wrong normals.
    opt.ccd_tolerance = 1e-9
    opt.ccd_iterations = 50
    opt.cone = "elliptic"
    opt.impratio = c.impratio
    opt.gravity = [0.0, 0.0, 0.0]  # the robot compensates the peg weight
    root.size.memory = "4M"

    friction = [c.friction, c.torsional_friction, 0.0]
    solref = [c.effective_timeconst_s, c.dampratio]
    root.default.geom.set_attributes(
        friction=friction, solref=solref, solimp=list(c.solimp), margin=0.0, gap=0.0,
        condim=4 if c.torsional_friction > 0 else 3,
    )

    root.asset.add("texture", name="grid", type="2d", builtin="checker", width=256, height=256,
                   rgb1=[0.25, 0.27, 0.3], rgb2=[0.3, 0.32, 0.35])
    root.asset.add("material", name="grid", texture="grid", texrepeat=[8, 8])
    root.asset.add("material", name="steel", rgba=[0.62, 0.64, 0.68, 1.0], specular=0.6)
    root.asset.add("material", name="block", rgba=[0.45, 0.5, 0.58, 1.0])
    root.visual.headlight.ambient = [0.4, 0.4, 0.4]
    root.worldbody.add("light", pos=[0, -0.1, 0.3], dir=[0, 0.3, -1])
    root.worldbody.add("geom", name="floor", type="plane", size=[0.2, 0.2, 0.01],
                       pos=[0, 0, -(g.hole_depth_mm + 15.0) * MM], material="grid",
                       contype=0, conaffinity=0)
    root.worldbody.add("camera", name="closeup", pos=[0.0, -0.07, 0.035],
                       xyaxes=[1, 0, 0, 0, 0.45, 0.9])
    root.worldbody.add("camera", name="overview", pos=[0.0, -0.18, 0.12],
                       xyaxes=[1, 0, 0, 0, 0.55, 0.83])

    if g.hole_shape == "square":
        _add_square_hole(root.worldbody, config)
    else:
        _add_round_hole(root.worldbody, config)
    _add_peg(root, config)
    _add_contact_sensor(root)
    return root


#: Data of each slot of the ``peg_contacts`` sensor: the number of peg contacts found, the
#: contact force in the contact frame (normal first), N, and the signed distance, m.
CONTACT_SLOT = ("found", "force_normal", "force_tangent1", "force_tangent2", "dist")
#: Contacts one peg–block geom pair can make (box–box: the 4 corners of a face on each side).
CONTACTS_PER_GEOM = 8


def _add_contact_sensor(root: mjcf.RootElement) -> None:
    """A ``contact`` sensor over every contact of the peg, deepest first: the penetration and
    the contact forces as sensor readings, which ``mujoco.batch`` exposes for every
    simulation (its contact lists cannot be bound). ``CONTACTS_PER_GEOM`` slots per block
    geom; the ``found`` count tells when a reading holds fewer contacts than there were."""
    blocks = [geom for geom in root.find_all("geom") if geom.name.startswith(HOLE_PREFIX)]
    root.sensor.add("contact", name="peg_contacts", body1=root.find("body", "peg"),
                    data="found force dist", reduce="mindist", num=CONTACTS_PER_GEOM * len(blocks))


def _box(parent, name, center_mm, half_mm, euler=None):
    kwargs = dict(name=HOLE_PREFIX + name, type="box", material="block",
                  pos=[v * MM for v in center_mm], size=[v * MM for v in half_mm])
    if euler is not None:
        kwargs["euler"] = list(euler)
    parent.add("geom", **kwargs)


def _add_square_hole(body, config: SimTaskConfig) -> None:
    g = config.geometry
    hw = 0.5 * g.hole_width_mm          # half width of the bore
    ch = g.chamfer_mm
    outer = g.block_half_width_mm       # half width of the block: hw + ch + block_margin_mm
    depth = g.hole_depth_mm
    bore_top = -ch                       # walls end where the chamfer starts
    wall_h = 0.5 * (depth + bore_top)    # half height of the bore walls
    wall_z = 0.5 * (-depth + bore_top)
    side = 0.5 * (outer - hw)            # half thickness of a wall slab
    for sign, axis in ((1, "xp"), (-1, "xn")):
        _box(body, f"wall_{axis}", (sign * (hw + side), 0, wall_z), (side, outer, wall_h))
    for sign, axis in ((1, "yp"), (-1, "yn")):
        _box(body, f"wall_{axis}", (0, sign * (hw + side), wall_z), (hw, side, wall_h))
    bottom_h = 2.5
    _box(body, "bottom", (0, 0, -depth - bottom_h), (outer, outer, bottom_h))
    if ch <= 0:
        return
    # Top plates around the chamfer, from z = -ch to z = 0.
    top_side = 0.5 * (outer - hw - ch)
    for sign, axis in ((1, "xp"), (-1, "xn")):
        _box(body, f"top_{axis}", (sign * (hw + ch + top_side), 0, -0.5 * ch),
             (top_side, outer, 0.5 * ch))
    for sign, axis in ((1, "yp"), (-1, "yn")):
        _box(body, f"top_{axis}", (0, sign * (hw + ch + top_side), -0.5 * ch),
             (hw + ch, top_side, 0.5 * ch))
    # 45° chamfer: boxes whose inner face is the slope from (hw, -ch) to (hw + ch, 0).
    # Box-box contacts are exact, so its lower edge may coincide with the walls' top edge.
    slope = _slope_box(hw, ch, ledge_mm=0.0)
    span = hw + ch
    (rad, cz), half, angle = slope
    _box(body, "chamfer_xp", (rad, 0, cz), (half[0], span, half[1]), (0, -angle, 0))
    _box(body, "chamfer_xn", (-rad, 0, cz), (half[0], span, half[1]), (0, angle, 0))
    _box(body, "chamfer_yp", (0, rad, cz), (span, half[0], half[1]), (angle, 0, 0))
    _box(body, "chamfer_yn", (0, -rad, cz), (span, half[0], half[1]), (-angle, 0, 0))


#: Round hole: width of a flat ring between the bore and the chamfer, mm (2 µm). Where
#: the chamfer's lower edge coincides with the bore's top edge, the convex (cylinder-box)
#: collider returns flipped normals that glue the peg to the wall. A tilted peg's corner
#: can rest on this ring: the round variant jams a little more than the square one.
ROUND_LEDGE_MM = 0.002


def _slope_box(bore: float, ch: float, ledge_mm: float):
    """Centre (radial, z), half sizes (along slope, thickness) and tilt of a chamfer box
    whose inner face runs from (bore + ledge_mm, -ch) to (bore + ch, 0), in mm/rad."""
    r1, z1, r2, z2 = bore + ledge_mm, -ch, bore + ch, 0.0
    angle = math.atan2(z2 - z1, r2 - r1)
    half_len = 0.5 * math.hypot(r2 - r1, z2 - z1)
    thick = 0.5 * ch
    # centre: slope midpoint, pushed half a thickness along the outward-down normal
    rad = 0.5 * (r1 + r2) + thick * math.sin(angle)
    z = 0.5 * (z1 + z2) - thick * math.cos(angle)
    return (rad, z), (half_len, thick), angle


def _add_round_hole(body, config: SimTaskConfig) -> None:
    """Polygon of ``round_segments`` tangent boxes whose inscribed circle is the bore."""
    g = config.geometry
    r = 0.5 * g.hole_width_mm
    n = g.round_segments
    ch = g.chamfer_mm
    depth = g.hole_depth_mm
    thick = 0.5 * g.block_margin_mm
    half_face = r * math.tan(math.pi / n) * 1.02
    wall_h = 0.5 * (depth - ch)
    wall_z = 0.5 * (-depth - ch)
    for k in range(n):
        a = 2 * math.pi * k / n
        ca, sa = math.cos(a), math.sin(a)
        d = r + thick
        body.add("geom", name=f"{HOLE_PREFIX}wall_{k}", type="box", material="block",
                 pos=[d * ca * MM, d * sa * MM, wall_z * MM],
                 size=[thick * MM, half_face * MM, wall_h * MM],
                 euler=[0, 0, a])
        if ch > 0:
            # The slope's outer end is wider than the bore face: widen it accordingly.
            face = (r + ch) * math.tan(math.pi / n) * 1.02
            (rad, z), (half_len, c_thick), angle = _slope_box(r, ch, ROUND_LEDGE_MM)
            body.add("geom", name=f"{HOLE_PREFIX}chamfer_{k}", type="box", material="block",
                     pos=[rad * ca * MM, rad * sa * MM, z * MM],
                     size=[half_len * MM, face * MM, c_thick * MM],
                     quat=_quat_z_then_y(a, -angle))
            tr = r + ch + thick
            body.add("geom", name=f"{HOLE_PREFIX}top_{k}", type="box", material="block",
                     pos=[tr * ca * MM, tr * sa * MM, -0.5 * ch * MM],
                     size=[thick * MM, (r + ch + 2 * thick) * math.tan(math.pi / n) * 1.02 * MM,
                           0.5 * ch * MM],
                     euler=[0, 0, a])
    outer = g.block_half_width_mm  # r + ch + 2 * thick
    body.add("geom", name=f"{HOLE_PREFIX}bottom", type="box", material="block",
             pos=[0, 0, (-depth - 2.5) * MM], size=[outer * MM, outer * MM, 2.5 * MM])


def _quat_z_then_y(yaw: float, pitch: float) -> list[float]:
    """Quaternion of a rotation by ``yaw`` about z followed by ``pitch`` about the new y."""
    qz = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    qy = np.array([math.cos(pitch / 2), 0, math.sin(pitch / 2), 0])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, qz, qy)
    return out.tolist()


def _add_peg(root: mjcf.RootElement, config: SimTaskConfig) -> None:
    g, k = config.geometry, config.controller
    half_w = 0.5 * g.peg_width_mm * MM
    half_l = 0.5 * g.peg_length_mm * MM
    # The wrist body carries the six compliant joints; its origin is the peg tip, so
    # qpos = 0 puts the tip at the hole's top centre. The peg is welded to it (a child
    # body without joints): the force/torque sensor between them reads the tool load.
    wrist = root.worldbody.add("body", name="wrist", pos=[0, 0, 0])
    wrist.add("inertial", pos=[0, 0, 2 * half_l], mass=0.01, diaginertia=[1e-7, 1e-7, 1e-7])
    centre = [0, 0, k.compliance_offset_mm * MM]
    armature = [k.translational_inertia_kg] * 3 + [k.rotational_inertia_kgm2] * 3
    axes = ([1, 0, 0], [0, 1, 0], [0, 0, 1]) * 2
    for name, axis, arm in zip(JOINTS, axes, armature):
        wrist.add("joint", name=name, type="slide" if name.startswith("slide") else "hinge",
                  axis=axis, pos=centre, armature=arm, damping=0.0, limited=False)
    peg = wrist.add("body", name="peg", pos=[0, 0, 0])
    if g.hole_shape == "square":
        peg.add("geom", name="peg", type="box", pos=[0, 0, half_l],
                size=[half_w, half_w, half_l], material="steel", density=7850)
    else:
        peg.add("geom", name="peg", type="cylinder", pos=[0, 0, half_l],
                size=[half_w, half_l], material="steel", density=7850)
    peg.add("site", name="tip", pos=[0, 0, 0], size=[0.4 * MM], rgba=[1, 0.2, 0.2, 1])
    peg.add("site", name="wrist", pos=[0, 0, 2 * half_l], size=[1 * MM], rgba=[0.2, 0.8, 0.2, 1])
    root.sensor.add("force", name="wrist_force", site="wrist")
    root.sensor.add("torque", name="wrist_torque", site="wrist")

    kp = [k.lateral_stiffness_n_per_m] * 2 + [0.0] + [k.rotational_stiffness_nm_per_rad] * 3
    kv = [k.lateral_damping] * 2 + [k.z_damping_ns_per_m] + [k.rotational_damping] * 3
    for name, p, v in zip(JOINTS, kp, kv):
        # biastype must be affine: the default "none" turns the spring into a constant force.
        root.actuator.add("general", name=f"impedance_{name}", joint=name, gaintype="fixed",
                          biastype="affine", gainprm=[p], biasprm=[0.0, -p, -v],
                          ctrllimited=False)
    lag = cell_lag_s(config)
    for name in JOINTS:
        if lag is None:
            root.actuator.add("motor", name=f"wrench_{name}", joint=name, gear=[1.0],
                              ctrllimited=False)
        else:  # the controller's lag: the applied wrench follows ctrl, exactly integrated per substep
            root.actuator.add("general", name=f"wrench_{name}", joint=name, gear=[1.0], gaintype="fixed",
                              gainprm=[1.0], biastype="none", dyntype="filterexact",
                              dynprm=[max(lag, MIN_LAG_S)], actearly=True, ctrllimited=False)


#: The smallest lag time constant the model takes, s: a filter of 0 is MuJoCo's mjMINVAL, and with
#: ``actearly`` a lag far below the substep applies the target at once (exp(-dt/tau) = 0).
MIN_LAG_S = 1e-12


def cell_lag_s(config: SimTaskConfig):
    """The wrench lag the model is built with, s, or ``None`` when the cell never lags (the
    ideal model: plain motors)."""
    robot, ranges = config.robot, config.randomize.ranges()
    if robot.wrench_lag_s > 0 or "wrench_lag_s" in ranges:
        return robot.wrench_lag_s
    return None


#: The compiled model's fields that move with the clearance (each affine in it).
CLEARANCE_FIELDS = ("geom_pos", "geom_size", "geom_aabb", "geom_rbound", "bvh_aabb")


class ModelVariation:
    """Per-episode parts and controller values as compiled-model fields: the clearance (every
    :data:`CLEARANCE_FIELDS` entry at the nominal clearance plus ``(c - c0)`` times its
    gradient, from a second model 1 µm wider; exact but for ``geom_rbound``, a bounding radius
    that is off by under 1 nm over ±10 µm), the friction (every geom's sliding friction)
    and the wrench lag (the wrench actuators' filter time constant).

    ``controller/linux/sim_cell.c`` does the same from the two ``.mjb`` files
    :func:`~peg_torchrl.compiled_controller.write_model` writes.
    """

    def __init__(self, config: SimTaskConfig, model: mujoco.MjModel, clearance: bool):
        self.clearance_um = config.geometry.clearance_um
        self.base = {name: getattr(model, name).copy() for name in CLEARANCE_FIELDS} if clearance else {}
        self.gradient = {}
        if clearance:
            wider = SimTaskConfig.from_overrides(base=config,
                                                 clearance_um=self.clearance_um + CLEARANCE_STEP_UM)
            other = mujoco.MjModel.from_xml_string(build_mjcf(wider).to_xml_string())
            self.gradient = {name: (getattr(other, name) - self.base[name]) / CLEARANCE_STEP_UM
                             for name in CLEARANCE_FIELDS}
        self.wrench_ids = np.array([model.actuator(f"wrench_{j}").id for j in JOINTS])

    def clearance_fields(self, clearance_um: np.ndarray) -> dict[str, np.ndarray]:
        """Field -> ``(k, ...)`` values for clearances ``(k,)``, µm."""
        d = np.asarray(clearance_um, dtype=np.float64).reshape(-1) - self.clearance_um
        out = {}
        for name, base in self.base.items():
            out[name] = base[None] + d.reshape(-1, *([1] * base.ndim)) * self.gradient[name]
        return out


#: The clearance step of the gradient model, µm.
CLEARANCE_STEP_UM = 1.0
