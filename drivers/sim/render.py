"""RGB-D rendering of the simulated world for the robot's color camera (Open3D ray casting).

One ray per color pixel, built from the *undistorted* coordinate of the pixel centre, so the image
carries the lens distortion of the scene's intrinsics. Depth is registered to color: the optical z
of the first hit, in millimetres. The static room and objects live in one ``RaycastingScene`` built
once; the person (body, arms, hands) is a second small scene built per frame and cast only inside
its image bounding box, merged by nearest hit.

Azure Kinect depth error model (noise on): the hardware spec bounds the systematic error by
11 mm + 0.1 % of distance and the random error by σ ≤ 17 mm; we use
``bias = bias_mm + bias_mm_per_m · z`` and ``σ = sigma_mm + sigma_mm_per_m2 · z²`` (defaults
1 mm + 1.5 mm/m and 1.5 mm + 1.5 mm/m², i.e. σ ≈ 7.5 mm at 2 m). No reading (0) outside
``depth_min_m..depth_max_m``, outside the NFOV depth field of view, at grazing angles, and for
part of the pixels at depth discontinuities; another part become flying pixels (a mix of the two
depths). With ``noise = false`` there is no bias, noise, dropout or flying pixel (range, FOV and
grazing limits stay).

Truth ids: index of the object in the scene (0..N-1), :data:`ID_ROOM` for floor and walls,
:data:`ID_PERSON` for the simulated person, :data:`ID_NONE` where a ray hits nothing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from ..types import RGBDFrame
from .geometry import pixel_ray_directions, project_points, transform_points, inv_T
from .scene import ObjectTruth, Scene

ID_NONE = -1
ID_ROOM = -2
ID_PERSON = -3
_LIGHT_DIR = np.array([0.35, 0.25, 1.0]) / np.linalg.norm([0.35, 0.25, 1.0])  # towards the light, world
_BACKGROUND_RGB = np.array([0.15, 0.15, 0.17], dtype=np.float32)


@dataclass(frozen=True)
class PersonMesh:
    """Triangles of the person in world coordinates with one color per triangle."""

    vertices_m: np.ndarray     # (V, 3) float32, world
    triangles: np.ndarray      # (F, 3) uint32
    colors_rgb: np.ndarray     # (F, 3) float32 0..1


@dataclass(frozen=True)
class PersonBody:
    """The person's body parts that stay put while they stand: ``(vertices, triangles, rgb)`` each.

    ``key`` identifies the posture; the renderer caches one static scene per key.
    """

    key: tuple
    parts: tuple


@dataclass
class _Hits:
    t: np.ndarray        # (N,) float32 ray parameter = optical z (m), inf on miss
    ids: np.ndarray      # (N,) int32 truth ids
    normals: np.ndarray  # (N, 3) float32 world normals
    colors: np.ndarray   # (N, 3) float32 shaded colors, 0..255


def _face_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit normals of triangles (counter-clockwise winding = outward)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(triangles)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _box_mesh(size, T_world_local) -> tuple[np.ndarray, np.ndarray]:
    """A box of ``size`` centred at the local origin, transformed to world."""
    m = o3d.geometry.TriangleMesh.create_box(*size)
    v = np.asarray(m.vertices) - np.asarray(size) / 2.0
    return transform_points(T_world_local, v), np.asarray(m.triangles)


def _object_meshes(obj: ObjectTruth) -> list[tuple[np.ndarray, np.ndarray]]:
    L, W, H = obj.dimensions_m
    T = obj.T_world_object
    if obj.shape == "box":
        return [_box_mesh((L, W, H), T)]
    if obj.shape == "cylinder":
        m = o3d.geometry.TriangleMesh.create_cylinder(radius=L / 2.0, height=H, resolution=48, split=1)
        return [(transform_points(T, np.asarray(m.vertices)), np.asarray(m.triangles))]
    # box_with_handle: a body box and an arch handle (two posts and a grip bar) along the length
    hh = obj.handle_height_m
    body_h = H - hh
    t = max(0.012, min(0.03, 0.08 * L))
    shift = lambda x, y, z: T @ np.array([[1, 0, 0, x], [0, 1, 0, y], [0, 0, 1, z], [0, 0, 0, 1.0]])  # noqa: E731
    parts = [_box_mesh((L, W, body_h), shift(0, 0, -H / 2 + body_h / 2))]
    post_x = 0.3 * L
    for sx in (-1, 1):
        parts.append(_box_mesh((t, t, hh), shift(sx * post_x, 0, H / 2 - hh / 2)))
    parts.append(_box_mesh((2 * post_x + t, t, t), shift(0, 0, H / 2 - t / 2)))
    return parts


class Renderer:
    """Renders color + depth + truth ids of one scene. Build once; render many poses."""

    def __init__(self, scene: Scene, seed: int = 0):
        self.scene = scene
        self.intrinsics = scene.camera.intrinsics
        self.noise = scene.noise
        self.seed = seed
        self._dirs_cam = pixel_ray_directions(self.intrinsics).astype(np.float32)
        d = self._dirs_cam
        self._inv_ray_norm = (1.0 / np.linalg.norm(d, axis=1)).astype(np.float32)  # rotation-invariant
        tan_h, tan_v = np.tan(np.radians(np.asarray(scene.camera.depth_fov_deg) / 2.0))
        self._in_depth_fov = (np.abs(d[:, 0]) <= tan_h) & (np.abs(d[:, 1]) <= tan_v)   # NFOV depth cone
        self._parts: list[tuple[np.ndarray, np.ndarray, int, np.ndarray]] = []   # vertices, triangles, id, color
        self._add_room()
        for obj in scene.object_truths():
            for v, f in _object_meshes(obj):
                self._add(v, f, obj.index, obj.color_rgb)
        self._scenes: dict = {}
        self._ray_cache: tuple[bytes, np.ndarray] | None = None
        self._hits_cache: tuple[tuple, _Hits] | None = None
        self._static_for(None)

    def _static_for(self, body: "PersonBody | None"):
        """The static ray-casting scene (room + objects + the standing person's body), cached per body."""
        key = None if body is None else body.key
        if key not in self._scenes:
            if len(self._scenes) > 4:
                self._scenes.pop(next(k for k in self._scenes if k is not None))
            parts = self._parts + ([] if body is None else [(v, f, ID_PERSON, np.asarray(c, np.float32))
                                                            for v, f, c in body.parts])
            rc = o3d.t.geometry.RaycastingScene()
            for v, f, _, _ in parts:
                rc.add_triangles(o3d.core.Tensor(np.asarray(v, np.float32)), o3d.core.Tensor(np.asarray(f, np.uint32)))
            # per-triangle tables: truth id and Lambert-shaded color (flat faces, closed meshes seen from outside)
            counts = np.array([len(f) for _, f, _, _ in parts])
            offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            normals = np.concatenate([_face_normals(v, f) for v, f, _, _ in parts])
            lambert = np.clip(normals @ _LIGHT_DIR, 0.0, 1.0)
            colors = np.concatenate([np.tile(c, (n, 1)) for (_, _, _, c), n in zip(parts, counts)])
            shaded = np.vstack([colors * (0.38 + 0.62 * lambert)[:, None], _BACKGROUND_RGB]) * 255.0
            tri_ids = np.concatenate([np.full(n, i, np.int32) for (_, _, i, _), n in zip(parts, counts)] +
                                     [np.array([ID_NONE], np.int32)])
            self._scenes[key] = (rc, offsets, tri_ids, shaded.astype(np.float32))
        return self._scenes[key]

    # --- scene ------------------------------------------------------------------
    def _add(self, vertices, triangles, truth_id: int, color) -> None:
        self._parts.append((np.asarray(vertices, np.float32), np.asarray(triangles, np.uint32), truth_id,
                            np.asarray(color, np.float32)))

    def _add_room(self) -> None:
        X, Y = self.scene.room_size_m
        Z = self.scene.room_height_m
        wall = 0.05
        T = lambda x, y, z: np.array([[1, 0, 0, x], [0, 1, 0, y], [0, 0, 1, z], [0, 0, 0, 1.0]])  # noqa: E731
        self._add(*_box_mesh((X + 2 * wall, Y + 2 * wall, wall), T(X / 2, Y / 2, -wall / 2)), ID_ROOM,
                  (0.55, 0.50, 0.45))
        wall_rgb = (0.82, 0.82, 0.78)
        for size, centre in [((wall, Y, Z), (-wall / 2, Y / 2, Z / 2)), ((wall, Y, Z), (X + wall / 2, Y / 2, Z / 2)),
                             ((X, wall, Z), (X / 2, -wall / 2, Z / 2)), ((X, wall, Z), (X / 2, Y + wall / 2, Z / 2))]:
            self._add(*_box_mesh(size, T(*centre)), ID_ROOM, wall_rgb)

    # --- ray casting ------------------------------------------------------------
    def _rays(self, T_world_camera: np.ndarray) -> np.ndarray:
        """World rays ``(H*W, 6)`` (origin, direction with optical z = 1) for all pixels; cached per pose."""
        key = np.asarray(T_world_camera, np.float64).tobytes()
        if self._ray_cache is not None and self._ray_cache[0] == key:
            return self._ray_cache[1]
        d_cam = self._dirs_cam
        R = T_world_camera[:3, :3].astype(np.float32)
        rays = np.empty((len(d_cam), 6), dtype=np.float32)
        rays[:, :3] = T_world_camera[:3, 3].astype(np.float32)
        x, y = d_cam[:, 0], d_cam[:, 1]        # z is 1; column arithmetic beats a (N,3)@(3,3) matmul
        for k in range(3):
            rays[:, 3 + k] = x * R[k, 0] + y * R[k, 1] + R[k, 2]
        rays.flags.writeable = False
        self._ray_cache = (key, rays)
        return rays

    def _cast(self, T_world_camera: np.ndarray, person: "PersonMesh | None",
              body: "PersonBody | None") -> tuple[_Hits, np.ndarray]:
        rays = self._rays(T_world_camera)
        static = self._static_hits(T_world_camera, body, rays)
        # the static hits are cached per pose: the person is merged into a copy
        hits = _Hits(t=static.t.copy(), ids=static.ids.copy(), normals=static.normals.copy(),
                     colors=static.colors.copy())
        if person is not None and len(person.triangles):
            self._merge_person(hits, rays, T_world_camera, person)
        return hits, rays

    def _static_hits(self, T_world_camera: np.ndarray, body: "PersonBody | None", rays: np.ndarray) -> _Hits:
        """Hits of the static scene for one pose, cached: a halted robot sees the same static scene."""
        key = (np.asarray(T_world_camera, np.float64).tobytes(), None if body is None else body.key)
        if self._hits_cache is not None and self._hits_cache[0] == key:
            return self._hits_cache[1]
        scene, offsets, tri_ids, shaded = self._static_for(body)
        r = scene.cast_rays(o3d.core.Tensor(rays))
        t = r["t_hit"].numpy()
        gid = r["geometry_ids"].numpy()
        miss = gid == o3d.t.geometry.RaycastingScene.INVALID_ID
        tri = offsets[np.where(miss, 0, gid)] + r["primitive_ids"].numpy()
        tri[miss] = len(tri_ids) - 1
        hits = _Hits(t=t, ids=tri_ids[tri], normals=r["primitive_normals"].numpy(), colors=shaded[tri])
        self._hits_cache = (key, hits)
        return hits

    def _merge_person(self, hits: _Hits, rays: np.ndarray, T_world_camera: np.ndarray, person: PersonMesh) -> None:
        intr = self.intrinsics
        p_cam = transform_points(inv_T(T_world_camera), person.vertices_m)
        in_front = p_cam[:, 2] > 0.05
        if not in_front.any():
            return
        if in_front.all():
            uv, _ = project_points(p_cam, intr)
            u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 2
            u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 2
            u0, v0 = max(u0, 0), max(v0, 0)
            u1, v1 = min(u1, intr.width - 1), min(v1, intr.height - 1)
            if u1 < u0 or v1 < v0:
                return
            vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
            index = (vv * intr.width + uu).ravel()
        else:
            index = np.arange(intr.width * intr.height)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(person.vertices_m.astype(np.float32)),
                            o3d.core.Tensor(person.triangles.astype(np.uint32)))
        r = scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays[index])))
        t = r["t_hit"].numpy()
        nearer = t < hits.t[index]
        sel = index[nearer]
        prim = r["primitive_ids"].numpy()[nearer]
        hits.t[sel] = t[nearer]
        hits.ids[sel] = ID_PERSON
        n = r["primitive_normals"].numpy()[nearer]
        hits.normals[sel] = n
        lambert = np.clip(np.abs(n @ _LIGHT_DIR.astype(np.float32)), 0.0, 1.0)
        hits.colors[sel] = person.colors_rgb[prim] * ((0.38 + 0.62 * lambert) * 255.0)[:, None]

    # --- public -----------------------------------------------------------------
    def render_truth_ids(self, T_world_camera: np.ndarray, person: PersonMesh | None = None,
                         body: PersonBody | None = None) -> np.ndarray:
        """Per-pixel truth id ``(H, W)`` int32 (object index, ID_ROOM, ID_PERSON or ID_NONE)."""
        hits, _ = self._cast(T_world_camera, person, body)
        return hits.ids.reshape(self.intrinsics.height, self.intrinsics.width)

    def render(self, T_world_camera: np.ndarray, stamp_ns: int = 0, seq: int = 0,
               person: PersonMesh | None = None, body: PersonBody | None = None) -> RGBDFrame:
        """Color (RGB uint8) and registered depth (uint16 mm) at camera pose ``T_world_camera``.

        ``person``: moving triangles (arms, hands) cast per frame; ``body``: the standing body, cached.
        """
        intr = self.intrinsics
        H, W = intr.height, intr.width
        hits, rays = self._cast(T_world_camera, person, body)
        rng = np.random.default_rng([self.seed, seq, 7]) if self.noise else None
        color = self._shade(hits, rays, rng)
        depth = self._depth(hits, rays, rng)
        return RGBDFrame(stamp_ns=int(stamp_ns), color_rgb=color.reshape(H, W, 3), depth_mm=depth.reshape(H, W),
                         intrinsics=intr, seq=int(seq))

    def _shade(self, hits: _Hits, rays: np.ndarray, rng) -> np.ndarray:
        """Shaded colors (per-triangle Lambert + ambient, see ``_static_for``) with a faint texture."""
        hit = np.isfinite(hits.t)
        d = rays[:, 3:]
        t = np.where(hit, hits.t, np.float32(0.0))
        arg = (rays[:, 0] + d[:, 0] * t) * np.float32(53.0)
        arg += (rays[:, 1] + d[:, 1] * t) * np.float32(41.0)
        arg += (rays[:, 2] + d[:, 2] * t) * np.float32(47.0)
        gain = np.sin(arg, out=arg)
        gain *= np.float32(0.05)
        gain += np.float32(1.0)
        rgb = hits.colors * gain[:, None]
        if rng is not None and self.scene.camera.color_noise > 0:   # luminance noise, one draw per pixel
            rgb += (rng.standard_normal(len(rgb), dtype=np.float32) * np.float32(self.scene.camera.color_noise))[:, None]
        rgb += np.float32(0.5)
        return np.clip(rgb, 0, 255, out=rgb).astype(np.uint8)

    def _depth(self, hits: _Hits, rays: np.ndarray, rng) -> np.ndarray:
        cam = self.scene.camera
        dn = cam.depth_noise
        z = hits.t
        hit = np.isfinite(z)
        valid = hit & (z >= cam.depth_min_m) & (z <= cam.depth_max_m) & self._in_depth_fov
        d, n = rays[:, 3:], hits.normals
        cos_inc = np.abs(n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1] + n[:, 2] * d[:, 2]) * self._inv_ray_norm
        valid &= cos_inc >= np.float32(np.cos(np.radians(dn.grazing_deg)))
        z_mm = np.where(hit, z, np.float32(0.0)) * np.float32(1000.0)
        if rng is not None:
            z_mm = self._edge_artifacts(z_mm, hit, rng, valid)
            z_m = z_mm * np.float32(0.001)
            sigma = np.float32(dn.sigma_mm) + np.float32(dn.sigma_mm_per_m2) * z_m * z_m
            z_mm += np.float32(dn.bias_mm) + np.float32(dn.bias_mm_per_m) * z_m
            z_mm += rng.standard_normal(len(z_mm), dtype=np.float32) * sigma
        valid &= z_mm > 0
        out = np.rint(np.clip(z_mm, 0, 65535, out=z_mm), out=z_mm)
        out[~valid] = 0
        return out.astype(np.uint16)

    def _edge_artifacts(self, z_mm: np.ndarray, hit: np.ndarray, rng, valid: np.ndarray) -> np.ndarray:
        """Dropout and flying pixels where a 4-neighbour differs by more than the edge threshold."""
        H, W = self.intrinsics.height, self.intrinsics.width
        dn = self.scene.camera.depth_noise
        img = np.where(hit, z_mm, 0.0).reshape(H, W)
        best_diff = np.zeros_like(img)
        best_other = img.copy()
        for axis, shift in ((0, 1), (0, -1), (1, 1), (1, -1)):
            other = np.roll(img, shift, axis=axis)
            diff = np.abs(other - img)
            take = diff > best_diff
            best_diff = np.where(take, diff, best_diff)
            best_other = np.where(take, other, best_other)
        edge = (best_diff > dn.edge_threshold_mm).ravel()
        if not edge.any():
            return z_mm
        idx = np.flatnonzero(edge)
        u = rng.random(len(idx), dtype=np.float32)
        drop = idx[u < dn.edge_invalid_probability]
        fly_mask = (u >= dn.edge_invalid_probability) & (u < dn.edge_invalid_probability + dn.flying_probability)
        fly = idx[fly_mask]
        out = z_mm.copy()
        valid[drop] = False
        other = best_other.ravel()[fly]
        w = rng.uniform(0.2, 0.8, len(fly)).astype(np.float32)
        has_other = other > 0
        out[fly] = np.where(has_other, w * out[fly] + (1 - w) * other, out[fly])
        return out
