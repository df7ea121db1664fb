"""World state of the DEM as structure-of-arrays, and the builder that assembles it.

Bodies (B of them) are convex polyhedra in one :class:`~dem_core.engine.geometry.ConvexGeometry`. Two
kinds:

- dynamic bodies (rubble, test blocks): integrated by :mod:`dem_core.engine.integrate`. Their body frame
  is the principal frame with the origin at the centroid — the builder rotates the vertices at
  creation so the inertia is diagonal (source study eq. 42-43, "initial orientation equal to
  principal axes") and composes the orientation so the body sits in the world as given.
- kinematic bodies: the convex parts of prescribed-motion structures (punch cylinder, hull
  subparts). Each belongs to a structure s with a pose (position X_s, quaternion Q_s) and a world
  velocity and angular velocity set by the caller; the force and moment on each structure are
  accumulated (moment about X_s: give the pose of the point you want moments about, e.g. the
  ship CG). Kinematic bodies count as infinite mass in contacts and feel no gravity, buoyancy or
  drag (their hydrostatics belong to the ship model).

Per-body arrays (B,): ``inverse_mass`` 1/kg (0 for kinematic), ``inertia`` (B,3) principal kg m^2,
``young`` Pa, ``friction`` -, ``density`` kg/m^3, ``is_rubble`` bool (cohesion acts between two
rubble bodies only), ``kinematic`` bool, ``volume`` m^3, ``lc_radius`` m (volume-equivalent
radius), ``mean_area`` m^2 (surface/4, drag), ``max_face_area`` m^2 (time-step rule),
``body_struct`` (structure index or -1), ``body_rel_position`` (B,3) / ``body_rel_quaternion``
(B,4) (part pose in its structure frame).

State: ``position`` (B,3) m, ``quaternion`` (B,4) wxyz body-to-world, ``velocity`` (B,3) m/s
world frame, ``omega_body`` (B,3) rad/s angular velocity in the BODY frame
(:meth:`World.omega_world` gives the world-frame one).

Planes (P): the solid half-space n·x <= d, n unit pointing out of the solid (the direction it
pushes); ``plane_normal`` (P,3), ``plane_offset`` (P,) m, ``plane_velocity`` (P,3) m/s (the plane
translates: d advances by n·v dt), ``plane_young``, ``plane_friction``, ``plane_active``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from dem_core.engine.geometry import ConvexGeometry, pack_polyhedra
from dem_core.engine.mass import batched_mass_properties
from dem_core.engine.quaternion import (quaternion_from_euler_zyx, quaternion_from_matrix,  # noqa: F401
                                        quaternion_multiply, quaternion_to_matrix)

__all__ = ["World", "WorldBuilder", "quaternion_from_euler_zyx", "quaternion_from_matrix",
           "quaternion_to_matrix"]

_IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


def _vec3(name, value):
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected 3 finite numbers, got {value!r}")
    return v


def _unit_quaternion(name, value):
    if value is None:
        return _IDENTITY_Q.copy()
    q = np.asarray(value, dtype=float).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-12:
        raise ValueError(f"{name}: expected a non-zero quaternion (w, x, y, z), got {value!r}")
    return q / np.linalg.norm(q)


def _positive(name, value, unit):
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name}: must be finite and > 0 {unit}, got {value!r}")
    return value


def _nonneg(name, value, unit="(-)"):
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name}: must be finite and >= 0 {unit}, got {value!r}")
    return value


@dataclass
class World:
    """All arrays of a DEM world (see the module docstring for meanings and units)."""

    geometry: ConvexGeometry
    # per-body properties
    inverse_mass: np.ndarray
    inertia: np.ndarray
    young: np.ndarray
    friction: np.ndarray
    density: np.ndarray
    is_rubble: np.ndarray
    kinematic: np.ndarray
    volume: np.ndarray
    lc_radius: np.ndarray
    mean_area: np.ndarray
    max_face_area: np.ndarray
    body_struct: np.ndarray
    body_rel_position: np.ndarray
    body_rel_quaternion: np.ndarray
    # per-body state
    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    omega_body: np.ndarray
    # structures (S)
    struct_position: np.ndarray
    struct_quaternion: np.ndarray
    struct_velocity: np.ndarray
    struct_omega: np.ndarray
    struct_names: tuple
    # planes (P)
    plane_normal: np.ndarray
    plane_offset: np.ndarray
    plane_velocity: np.ndarray
    plane_young: np.ndarray
    plane_friction: np.ndarray
    plane_active: np.ndarray

    STATE_FIELDS = ("position", "quaternion", "velocity", "omega_body", "struct_position",
                    "struct_quaternion", "struct_velocity", "struct_omega", "plane_offset",
                    "plane_velocity", "plane_active")

    @property
    def n_bodies(self) -> int:
        return self.position.shape[0]

    @property
    def mass(self) -> np.ndarray:
        """Body masses, kg (inf for kinematic bodies)."""
        with np.errstate(divide="ignore"):
            return 1.0 / self.inverse_mass

    @property
    def dynamic_bodies(self) -> np.ndarray:
        return np.flatnonzero(~self.kinematic).astype(np.int64)

    @property
    def kinematic_bodies(self) -> np.ndarray:
        return np.flatnonzero(self.kinematic).astype(np.int64)

    def omega_world(self) -> np.ndarray:
        """Angular velocities in the world frame, rad/s (B,3)."""
        r = quaternion_to_matrix(self.quaternion)
        return np.einsum("bij,bj->bi", r, self.omega_body)

    def set_omega_world(self, bodies, omega):
        """Set the angular velocity of ``bodies`` from world-frame values (rad/s)."""
        bodies = np.atleast_1d(np.asarray(bodies, dtype=np.int64))
        r = quaternion_to_matrix(self.quaternion[bodies])
        self.omega_body[bodies] = np.einsum("bji,bj->bi", r, np.atleast_2d(omega))

    def to_arrays(self) -> dict:
        """Every array of the world (geometry as ``geometry.<field>``): for np.savez and
        :meth:`from_arrays` (no pickling needed)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "geometry":
                for g in fields(ConvexGeometry):
                    out[f"geometry.{g.name}"] = getattr(value, g.name)
            elif f.name == "struct_names":
                out[f.name] = np.asarray(value, dtype=str)
            else:
                out[f.name] = value
        return out

    @classmethod
    def from_arrays(cls, arrays) -> "World":
        """Inverse of :meth:`to_arrays` (copies the arrays)."""
        geom = ConvexGeometry(**{g.name: np.array(arrays[f"geometry.{g.name}"])
                                 for g in fields(ConvexGeometry)})
        kwargs = {}
        for f in fields(cls):
            if f.name == "geometry":
                kwargs[f.name] = geom
            elif f.name == "struct_names":
                kwargs[f.name] = tuple(str(s) for s in np.asarray(arrays[f.name]).tolist())
            else:
                kwargs[f.name] = np.array(arrays[f.name])
        return cls(**kwargs)

    def state(self) -> dict:
        """Copies of the time-varying arrays (see STATE_FIELDS)."""
        return {name: getattr(self, name).copy() for name in self.STATE_FIELDS}

    def set_state(self, state: dict):
        """Overwrite the time-varying arrays in place (shapes must match)."""
        for name in self.STATE_FIELDS:
            target = getattr(self, name)
            value = np.asarray(state[name])
            if value.shape != target.shape:
                raise ValueError(f"state[{name!r}]: shape {value.shape}, expected {target.shape}")
            target[...] = value


class WorldBuilder:
    """Collects bodies, structures and planes, then :meth:`build` packs them into a World.

    Example::

        wb = WorldBuilder()
        ids = wb.add_rubble(rubble_set, positions, density=900, young_modulus=90900,
                            friction=1.0)
        wb.add_plane(normal=(0, 0, -1), point=(0, 0, -0.018), young_modulus=90900, friction=1.0)
        punch = wb.add_structure([cylinder_vertices], position=(0, 0, 0.3),
                                 young_modulus=200e9, friction=0.2, velocity=(0, 0, -0.007))
        world = wb.build()
    """

    def __init__(self):
        self._vertices = []        # list of (k,3) in the body's given frame
        self._position = []        # world position of that frame's origin (dynamic)
        self._orientation = []     # orientation of that frame
        self._velocity = []
        self._omega_world = []
        self._density = []
        self._young = []
        self._labels = {}       # body index -> its name in errors (structure parts)
        self._friction = []
        self._rubble = []
        self._struct = []          # -1 for dynamic
        self._unit_inertia = []    # None, or (volume, inertia 3x3 at unit density, centroid)
        self._structs = []         # dicts
        self._planes = []

    # ------------------------------------------------------------------ bodies
    def add_body(self, vertices, *, position, density, young_modulus, friction,
                 is_rubble=False, orientation=None, velocity=(0.0, 0.0, 0.0),
                 angular_velocity=(0.0, 0.0, 0.0)) -> int:
        """Add one dynamic convex body; returns its index.

        vertices (k,3) m in a frame of the caller's choice; the world points are
        position + R(orientation) · vertices. density kg/m^3, young_modulus Pa, friction -,
        velocity m/s (of the centroid), angular_velocity rad/s (world frame).
        """
        v = np.asarray(vertices, dtype=float)
        self._append(v, _vec3("position", position), _unit_quaternion("orientation", orientation),
                     _vec3("velocity", velocity), _vec3("angular_velocity", angular_velocity),
                     _positive("density", density, "kg/m^3"),
                     _positive("young_modulus", young_modulus, "Pa"),
                     _nonneg("friction", friction), bool(is_rubble), -1, None)
        return len(self._vertices) - 1

    def add_rubble(self, rubble, positions, *, density, young_modulus, friction,
                   orientations=None, velocities=None) -> np.ndarray:
        """Add the pieces of a RubbleSet (dem_core.generate_rubble) as rubble bodies at the
        centroid ``positions`` (n,3) m; optional ``orientations`` (n,4) and ``velocities`` (n,3).
        Returns the body indices."""
        n = len(rubble.volume)
        positions = np.asarray(positions, dtype=float)
        if positions.shape != (n, 3) or not np.all(np.isfinite(positions)):
            raise ValueError(f"positions: expected ({n}, 3) finite m, got {positions.shape}")
        density = _positive("density", density, "kg/m^3")
        young_modulus = _positive("young_modulus", young_modulus, "Pa")
        friction = _nonneg("friction", friction)
        first = len(self._vertices)
        for i in range(n):
            v = rubble.flat_vertices[rubble.vert_offset[i]:rubble.vert_offset[i + 1]]
            q = None if orientations is None else orientations[i]
            vel = (0.0, 0.0, 0.0) if velocities is None else velocities[i]
            self._append(np.array(v), positions[i], _unit_quaternion("orientations", q),
                         _vec3("velocities", vel), np.zeros(3), density, young_modulus,
                         friction, True, -1,
                         (float(rubble.volume[i]), np.array(rubble.inertia[i])))
        return np.arange(first, first + n, dtype=np.int64)

    def add_structure(self, parts, *, position, young_modulus, friction, orientation=None,
                      velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0),
                      name="structure", part_labels=None) -> int:
        """Add a prescribed-motion structure made of convex ``parts`` (list of (k,3) vertex
        arrays, m, in the structure frame); world points = position + R(orientation)·part.
        velocity m/s and angular_velocity rad/s (world frame) of the pose point. Forces and
        moments (about the pose point) are reported per structure. Returns the structure index.
        ``part_labels``: what each part is called in an error about its geometry (default
        "<name> part <k>"), instead of its index among all bodies.
        """
        if len(parts) == 0:
            raise ValueError("parts: need at least one convex part")
        if part_labels is None:
            part_labels = [f"{name} part {k}" for k in range(len(parts))]
        if len(part_labels) != len(parts):
            raise ValueError(f"part_labels: {len(part_labels)} labels for {len(parts)} parts")
        s = len(self._structs)
        self._structs.append(dict(position=_vec3("position", position),
                                  orientation=_unit_quaternion("orientation", orientation),
                                  velocity=_vec3("velocity", velocity),
                                  omega=_vec3("angular_velocity", angular_velocity),
                                  name=str(name)))
        young_modulus = _positive("young_modulus", young_modulus, "Pa")
        friction = _nonneg("friction", friction)
        for part, label in zip(parts, part_labels):
            self._labels[len(self._vertices)] = str(label)
            self._append(np.asarray(part, dtype=float), np.zeros(3), _IDENTITY_Q.copy(),
                         np.zeros(3), np.zeros(3), 1.0, young_modulus, friction, False, s, None)
        return s

    def _append(self, v, position, orientation, velocity, omega, density, young, friction,
                rubble, struct, unit_inertia):
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.all(np.isfinite(v)):
            raise ValueError(f"vertices: expected a finite (k >= 4, 3) array in m, got shape "
                             f"{v.shape}")
        self._vertices.append(v)
        self._position.append(position)
        self._orientation.append(orientation)
        self._velocity.append(velocity)
        self._omega_world.append(omega)
        self._density.append(density)
        self._young.append(young)
        self._friction.append(friction)
        self._rubble.append(rubble)
        self._struct.append(struct)
        self._unit_inertia.append(unit_inertia)

    # ------------------------------------------------------------------ planes
    def add_plane(self, normal, point, *, young_modulus, friction, velocity=(0.0, 0.0, 0.0),
                  active=True) -> int:
        """Add a plane through ``point`` (m): solid on the side opposite to ``normal`` (the
        normal points into the free region, the way the plane pushes). ``velocity`` m/s
        translates the plane (prescribed motion, e.g. the ridge-creation auxiliary planes)."""
        n = _vec3("normal", normal)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            raise ValueError("normal: must be a non-zero vector")
        n = n / norm
        p = _vec3("point", point)
        self._planes.append(dict(normal=n, offset=float(n @ p),
                                 velocity=_vec3("velocity", velocity),
                                 young=_positive("young_modulus", young_modulus, "Pa"),
                                 friction=_nonneg("friction", friction), active=bool(active)))
        return len(self._planes) - 1

    # ------------------------------------------------------------------ build
    def build(self) -> World:
        """Pack everything into a World (geometry in principal body frames)."""
        if not self._vertices:
            raise ValueError("WorldBuilder: add at least one body before build()")
        n = len(self._vertices)
        try:
            raw = pack_polyhedra(self._vertices)
        except ValueError as exc:
            # name the body as the caller knows it (a hull part), not by its index in the list
            import re
            m = re.match(r"list_of_vertex_arrays\[(\d+)\]: (.*)", str(exc), re.S)
            if m is None:
                raise
            i = int(m.group(1))
            label = self._labels.get(i, f"body {i}")
            raise ValueError(f"{label}: {m.group(2)}") from None
        vol, centroid, inertia, area = batched_mass_properties(
            raw.vertices, raw.vert_offset, raw.triangles, raw.tri_offset)
        for i, given in enumerate(self._unit_inertia):
            if given is not None:  # the rubble generator's own Tonon values, same method
                vol[i] = given[0]
                inertia[i] = given[1]
        struct = np.asarray(self._struct, dtype=np.int64)
        kinematic = struct >= 0
        # principal frames of dynamic bodies; kinematic parts keep the structure axes
        evals = np.ones((n, 3))
        rot = np.tile(np.eye(3), (n, 1, 1))
        dyn = np.flatnonzero(~kinematic)
        if dyn.size:
            w, vecs = np.linalg.eigh(inertia[dyn])
            det = np.linalg.det(vecs)
            vecs[:, :, 2] *= np.sign(det)[:, None]
            evals[dyn] = w
            rot[dyn] = vecs
        body_count = np.diff(raw.vert_offset)
        face_count = np.diff(raw.face_offset)
        c_v = np.repeat(centroid, body_count, axis=0)
        r_v = np.repeat(rot, body_count, axis=0)
        vertices = np.einsum("kji,kj->ki", r_v, raw.vertices - c_v)  # R^T (v - c)
        c_f = np.repeat(centroid, face_count, axis=0)
        r_f = np.repeat(rot, face_count, axis=0)
        face_d = raw.face_d - np.einsum("ki,ki->k", raw.face_normal, c_f)
        face_normal = np.einsum("kji,kj->ki", r_f, raw.face_normal)
        radius = np.sqrt(np.maximum.reduceat(np.einsum("ki,ki->k", vertices, vertices),
                                             raw.vert_offset[:-1]))
        geom = ConvexGeometry(vert_offset=raw.vert_offset, vertices=np.ascontiguousarray(vertices),
                              face_offset=raw.face_offset,
                              face_normal=np.ascontiguousarray(face_normal), face_d=face_d,
                              loop_offset=raw.loop_offset, loop_vertex=raw.loop_vertex,
                              tri_offset=raw.tri_offset, triangles=raw.triangles,
                              bounding_radius=radius)
        # largest polygon face area of each body (Newell), for the time-step rule
        lv = raw.loop_vertex
        nxt = np.arange(len(lv)) + 1
        nxt[raw.loop_offset[1:] - 1] = raw.loop_offset[:-1]
        cross = np.cross(vertices[lv], vertices[lv[nxt]])
        face_area = 0.5 * np.linalg.norm(np.add.reduceat(cross, raw.loop_offset[:-1], axis=0),
                                         axis=1)
        max_face_area = np.maximum.reduceat(face_area, raw.face_offset[:-1])

        density = np.asarray(self._density)
        q_principal = quaternion_from_matrix(rot)
        orientation = np.asarray(self._orientation)
        position = np.asarray(self._position)
        r_orient = quaternion_to_matrix(orientation)
        world_centroid = position + np.einsum("bij,bj->bi", r_orient, centroid)
        quaternion = quaternion_multiply(orientation, q_principal)
        inverse_mass = np.where(kinematic, 0.0, 1.0 / (density * vol))
        inertia_diag = np.where(kinematic[:, None], 1.0, density[:, None] * evals)
        if np.any(inertia_diag <= 0.0) or np.any(vol <= 0.0):
            bad = int(np.flatnonzero((inertia_diag <= 0).any(axis=1) | (vol <= 0))[0])
            raise ValueError(f"body {bad}: degenerate mass properties (volume {vol[bad]:g} m^3)")
        quaternion_now = quaternion.copy()
        omega_world = np.asarray(self._omega_world)
        r_now = quaternion_to_matrix(quaternion_now)
        omega_body = np.einsum("bji,bj->bi", r_now, omega_world)

        n_s = len(self._structs)
        struct_position = np.array([s["position"] for s in self._structs]).reshape(n_s, 3)
        struct_quaternion = np.array([s["orientation"] for s in self._structs]).reshape(n_s, 4)
        struct_velocity = np.array([s["velocity"] for s in self._structs]).reshape(n_s, 3)
        struct_omega = np.array([s["omega"] for s in self._structs]).reshape(n_s, 3)
        body_rel_position = np.where(kinematic[:, None], centroid, 0.0)
        body_rel_quaternion = np.tile(_IDENTITY_Q, (n, 1))

        n_p = len(self._planes)
        world = World(
            geometry=geom,
            inverse_mass=inverse_mass,
            inertia=np.ascontiguousarray(inertia_diag),
            young=np.asarray(self._young, dtype=float),
            friction=np.asarray(self._friction, dtype=float),
            density=density,
            is_rubble=np.asarray(self._rubble, dtype=np.bool_),
            kinematic=kinematic,
            volume=vol,
            lc_radius=np.cbrt(3.0 * vol / (4.0 * np.pi)),
            mean_area=area / 4.0,
            max_face_area=max_face_area,
            body_struct=struct,
            body_rel_position=np.ascontiguousarray(body_rel_position),
            body_rel_quaternion=body_rel_quaternion,
            position=np.ascontiguousarray(world_centroid),
            quaternion=np.ascontiguousarray(quaternion_now),
            velocity=np.ascontiguousarray(np.asarray(self._velocity, dtype=float)),
            omega_body=np.ascontiguousarray(omega_body),
            struct_position=struct_position,
            struct_quaternion=struct_quaternion,
            struct_velocity=struct_velocity,
            struct_omega=struct_omega,
            struct_names=tuple(s["name"] for s in self._structs),
            plane_normal=np.array([p["normal"] for p in self._planes]).reshape(n_p, 3),
            plane_offset=np.array([p["offset"] for p in self._planes], dtype=float),
            plane_velocity=np.array([p["velocity"] for p in self._planes]).reshape(n_p, 3),
            plane_young=np.array([p["young"] for p in self._planes], dtype=float),
            plane_friction=np.array([p["friction"] for p in self._planes], dtype=float),
            plane_active=np.array([p["active"] for p in self._planes], dtype=np.bool_),
        )
        return world
