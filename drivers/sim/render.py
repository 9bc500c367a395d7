"""RGB-D rendering of the simulated world for the robot's color camera (Open3D ray casting).

One ray per color pixel, built from the *undistorted* coordinate of the pixel centre, so the image
carries the lens distortion of the scene's intrinsics. Depth is registered to color: the optical z
of the first hit, in millimetres. The static room and objects (and the standing person's body) live
in one ``RaycastingScene`` built once per body; their hits, shading, validity and edge map are kept
for the last camera pose. The moving person (arms, hands) is a second small scene built per frame,
cast only at pixels whose rays can reach its triangles (a cell grid in the undistorted normalized
plane), its unmoved triangles reused from the previous frame, and merged by nearest hit; only the
pixels it covers (plus their neighbours for the edge map) are shaded anew. ``Renderer(cache=False)``
renders every frame from scratch and gives the same frames (tests check bit equality).

Azure Kinect depth error model (noise on): the hardware spec bounds the systematic error by
11 mm + 0.1 % of distance and the random error by σ ≤ 17 mm; we use
``bias = bias_mm + bias_mm_per_m · z`` and ``σ = sigma_mm + sigma_mm_per_m2 · z²`` (defaults
1 mm + 1.5 mm/m and 1.5 mm + 1.5 mm/m², i.e. σ ≈ 7.5 mm at 2 m). No reading (0) outside
``depth_min_m..depth_max_m``, outside the NFOV depth field of view, at grazing angles, and for
part of the pixels at depth discontinuities; another part become flying pixels (a mix of the two
depths). With ``noise = false`` there is no bias, noise, dropout or flying pixel (range, FOV and
grazing limits stay). Depth neighbours across the image border do not count for edges. The Gaussian
pixel noise is taken from a cached block of normals at random per-frame offsets (see :class:`Renderer`).

Truth ids: index of the object in the scene (0..N-1), :data:`ID_ROOM` for floor and walls,
:data:`ID_PERSON` for the simulated person, :data:`ID_NONE` where a ray hits nothing.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from labelbot.drivers.sim.geometry import inv_T, pixel_ray_directions, transform_points
from labelbot.drivers.sim.scene import ObjectTruth, Scene
from labelbot.wire.types import RGBDFrame

ID_NONE = -1
ID_ROOM = -2
ID_PERSON = -3
_LIGHT_DIR = np.array([0.35, 0.25, 1.0]) / np.linalg.norm([0.35, 0.25, 1.0])  # towards the light, world
_BACKGROUND_RGB = np.array([0.15, 0.15, 0.17], dtype=np.float32)


Color = tuple[float, float, float]
# the ray-casting scene of the static parts, each triangle's first index per part, truth id and shaded color
_StaticScene = tuple[o3d.t.geometry.RaycastingScene, np.ndarray, np.ndarray, np.ndarray]


def _tensor(a: np.ndarray) -> o3d.core.Tensor:
    """An Open3D tensor holding a copy of ``a`` (its dtype and device inferred)."""
    # Open3D's stubs list the constructor's dtype and device without their defaults
    return o3d.core.Tensor(a)  # type: ignore[call-overload]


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

    key: tuple[object, ...]
    parts: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]


# a cached static scene: per body key (None: no person), and per camera pose (the pose's bytes, the body key)
BodyKey = tuple[object, ...] | None
PoseKey = tuple[bytes, BodyKey]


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


def _box_mesh(size: tuple[float, float, float], T_world_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


_CELL_PX = 6           # person rays: only pixels in cells (about this size) its triangles may touch
_CELL_EPS = 1e-5       # slack of the cell test in the normalized plane (~0.006 px)
_NEAR_M = 0.05         # person vertices nearer than this: cast the whole frame


class _CellGrid:
    """A regular grid over the undistorted normalized plane (x/z, y/z) and the pixels in each cell.

    A camera ray through a pixel has direction ``(x, y, 1)``; a triangle in front of the camera is
    hit by it only if ``(x, y)`` lies in the triangle projected onto the plane z = 1 (straight
    edges), so the pixels of the cells no projected triangle touches cannot see the person.
    """

    def __init__(self, dirs_cam: np.ndarray, fx_px: float, cell_px: float):
        x, y = dirs_cam[:, 0].astype(np.float64), dirs_cam[:, 1].astype(np.float64)
        self.size = cell_px / fx_px
        self.x0, self.y0 = x.min() - self.size / 2, y.min() - self.size / 2
        self.nx = int((x.max() - self.x0) / self.size) + 2
        self.ny = int((y.max() - self.y0) / self.size) + 2
        cell = ((y - self.y0) // self.size).astype(np.int64) * self.nx + ((x - self.x0) // self.size).astype(np.int64)
        self.order = np.argsort(cell, kind="stable")     # pixel indices grouped by cell
        self.count = np.bincount(cell, minlength=self.nx * self.ny)
        self.start = np.cumsum(self.count) - self.count

    def pixels(self, xy: np.ndarray) -> np.ndarray:
        """Flat pixel indices in cells touched by the triangles ``xy`` (F, 3, 2), normalized plane."""
        s, eps = self.size, _CELL_EPS
        ylo, yhi = xy[:, :, 1].min(axis=1), xy[:, :, 1].max(axis=1)
        r0 = np.clip(np.floor((ylo - eps - self.y0) / s), 0, self.ny - 1).astype(np.int64)
        r1 = np.clip(np.floor((yhi + eps - self.y0) / s), -1, self.ny - 1).astype(np.int64)
        n_rows = np.maximum(r1 - r0 + 1, 0)
        tri = np.repeat(np.arange(len(xy)), n_rows)
        row = r0[tri] + np.arange(len(tri)) - np.repeat(np.cumsum(n_rows) - n_rows, n_rows)
        band0 = np.maximum(self.y0 + row * s, ylo[tri]) - eps     # the strip of the row, within the triangle's y
        band1 = np.minimum(self.y0 + (row + 1) * s, yhi[tri]) + eps
        xlo = np.full(len(tri), np.inf)
        xhi = np.full(len(tri), -np.inf)
        # x-range of each edge clipped to the strip; their union is the triangle's. A horizontal edge
        # adds nothing: its end points are on the other edges (an all-horizontal triangle is never hit).
        a, b = xy, np.roll(xy, -1, axis=1)
        dy = b[:, :, 1] - a[:, :, 1]
        sloped = np.abs(dy) > 1e-15
        slope = np.divide(b[:, :, 0] - a[:, :, 0], dy, out=np.zeros_like(dy), where=sloped)
        e0 = np.where(sloped, np.minimum(a[:, :, 1], b[:, :, 1]), 1e30)   # never inside a strip
        e1 = np.where(sloped, np.maximum(a[:, :, 1], b[:, :, 1]), -1e30)
        for i in range(3):
            c0 = np.maximum(e0[tri, i], band0)
            c1 = np.minimum(e1[tri, i], band1)
            inside = c0 <= c1
            ax, ay, k = a[tri, i, 0], a[tri, i, 1], slope[tri, i]
            xa = ax + (c0 - ay) * k
            xb = ax + (c1 - ay) * k
            lo_i, hi_i = np.minimum(xa, xb), np.maximum(xa, xb)
            np.minimum(xlo, np.where(inside, lo_i, np.inf), out=xlo)
            np.maximum(xhi, np.where(inside, hi_i, -np.inf), out=xhi)
        ok = xlo <= xhi
        c0 = np.clip(np.floor((xlo[ok] - eps - self.x0) / s), 0, self.nx).astype(np.int64)
        c1 = np.clip(np.floor((xhi[ok] + eps - self.x0) / s) + 1, 0, self.nx).astype(np.int64)
        row = row[ok]
        span = np.bincount(row * (self.nx + 1) + c0, minlength=self.ny * (self.nx + 1))
        span -= np.bincount(row * (self.nx + 1) + c1, minlength=self.ny * (self.nx + 1))
        touched = np.cumsum(span.reshape(self.ny, self.nx + 1), axis=1)[:, :-1].ravel() > 0
        cells = np.flatnonzero(touched & (self.count > 0))
        n = self.count[cells]
        k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + np.repeat(self.start[cells], n)
        return self.order[k]


@dataclass
class _PoseCache:
    """Everything deterministic about the static scene at one camera pose (flat pixel arrays)."""

    key: PoseKey
    rays: np.ndarray       # (N, 6) float32 world rays
    hits: _Hits
    base_rgb: np.ndarray   # (N, 3) float32 shaded color + texture + 0.5 (before noise)
    z_mm: np.ndarray       # (N,) float32 optical z, 0 on miss
    valid: np.ndarray      # (N,) bool range, depth FOV and grazing limits
    zb_mm: np.ndarray | None       # (N,) float32 z + bias (noise on)
    sigma_mm: np.ndarray | None    # (N,) float32 noise σ (noise on)
    edge: np.ndarray | None        # (N,) bool depth discontinuity (noise on)
    color_u8: np.ndarray | None    # (N, 3) final color (noise off)
    depth_u16: np.ndarray | None   # (N,) final depth (noise off)


@dataclass
class _PersonHits:
    """Pixels where the moving person is nearer than the static scene, with its hits there."""

    sel: np.ndarray        # (K,) int64 flat pixel indices
    t: np.ndarray          # (K,) float32
    normals: np.ndarray    # (K, 3) float32
    colors: np.ndarray     # (K, 3) float32 shaded, 0..255


# hits of some of the person's triangles: (flat pixel indices, t, normals, triangle indices)
_Layer = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass
class _StablePart:
    """The hits of the person's triangles that did not move, while they stay put."""

    hits: _Layer
    tri: np.ndarray     # (F,) bool: those triangles
    vids: np.ndarray    # their vertex indices
    V: np.ndarray       # and those vertices


@dataclass
class _PersonPrev:
    """The previous frame's person mesh at one camera pose, and its unmoved part."""

    pose: PoseKey
    F: np.ndarray
    V: np.ndarray
    stable: _StablePart | None = None


class _PersonCaster:
    """The moving person (arms, hands) ray cast over the static scene of a pose, frame by frame.

    Cached path (``cache=True``): only the pixels in the cells of ``cells`` its triangles can touch
    are cast, and the triangles that did not move since the previous frame keep their hits.
    """

    def __init__(self, cells: _CellGrid, cache: bool) -> None:
        self._cells = cells
        self.cache = cache
        self._prev: _PersonPrev | None = None

    def hits(self, pc: _PoseCache, T_world_camera: np.ndarray, person: PersonMesh | None) -> _PersonHits | None:
        """The moving person merged over the static scene: its pixels, hits and shaded colors.

        Cached path: the triangles whose vertices did not move since the previous frame (the
        resting hand while the other points) are cast once and their hits kept while they stay
        put; the moving triangles are cast only in the cells they can touch.
        """
        if person is None or not len(person.triangles):
            return None
        V = np.asarray(person.vertices_m, np.float32)
        F = np.asarray(person.triangles, np.uint32)
        p_cam = transform_points(inv_T(T_world_camera), V)
        if not (p_cam[:, 2] > 0.0).any():
            return None
        everything = np.ones(len(F), bool)
        if not self.cache or (p_cam[:, 2] <= _NEAR_M).any():
            self._prev = None
            layers = [self._cast_part(pc, V, F, everything, None)]
        else:
            stable, moving = self._stable_part(pc, V, F, p_cam)
            layers = [stable, self._cast_part(pc, V, F, moving, p_cam) if moving.any() else None]
        return self._merge_layers(pc, [lay for lay in layers if lay is not None and len(lay[0])], person)

    def _stable_part(self, pc: _PoseCache, V: np.ndarray, F: np.ndarray,
                     p_cam: np.ndarray) -> tuple[_Layer | None, np.ndarray]:
        """``(hits of the unmoved triangles or None, mask of the triangles to cast now)``; updates the cache."""
        prev = self._prev
        moving = np.ones(len(F), bool)
        stable = None
        if prev is not None and prev.pose == pc.key and np.array_equal(prev.F, F):
            if prev.stable is not None and np.array_equal(V[prev.stable.vids], prev.stable.V):
                prev.V = V.copy()
                return prev.stable.hits, ~prev.stable.tri
            still = (V == prev.V).all(axis=1)[F].all(axis=1)
            if still.any():
                stable = self._cast_part(pc, V, F, still, p_cam)
                vids = np.unique(F[still])
                self._prev = _PersonPrev(pose=pc.key, F=F.copy(), V=V.copy(),
                                         stable=None if stable is None else _StablePart(stable, still, vids, V[vids]))
                return stable, ~still
        self._prev = _PersonPrev(pose=pc.key, F=F.copy(), V=V.copy())
        return stable, moving

    def _cast_part(self, pc: _PoseCache, V: np.ndarray, F: np.ndarray, part: np.ndarray,
                   p_cam: np.ndarray | None) -> _Layer | None:
        """Hits ``(pixels, t, normals, triangle ids)`` of triangles ``F[part]`` nearer than the static scene.

        ``p_cam`` None: cast every pixel, else only those in cells the projected triangles touch.
        """
        sub = F[part]
        if p_cam is None:
            index = np.arange(len(pc.z_mm))
        else:
            index = self._cells.pixels((p_cam[:, :2] / p_cam[:, 2:3])[sub])
            if not len(index):
                return None
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(_tensor(V), _tensor(np.ascontiguousarray(sub)))
        r = scene.cast_rays(_tensor(np.ascontiguousarray(pc.rays[index])))
        t = r["t_hit"].numpy()
        nearer = t < pc.hits.t[index]
        tri = np.flatnonzero(part)[r["primitive_ids"].numpy()[nearer]]
        return index[nearer], t[nearer], r["primitive_normals"].numpy()[nearer], tri

    @staticmethod
    def _merge_layers(pc: _PoseCache, layers: list[_Layer], person: PersonMesh) -> _PersonHits | None:
        """The nearest of the person's hit layers per pixel, shaded (two-sided Lambert + ambient)."""
        if not layers:
            return None
        if len(layers) == 1:
            sel, t, n, tri = layers[0]
        else:
            t_best = pc.hits.t.copy()
            owner = np.full(len(t_best), -1, np.int32)
            offset = 0
            for idx, t, _, _ in layers:      # on a tie the earlier (stable) layer wins
                m = np.flatnonzero(t < t_best[idx])
                t_best[idx[m]] = t[m]
                owner[idx[m]] = offset + m
                offset += len(idx)
            sel = np.flatnonzero(owner >= 0)
            rows = owner[sel]
            t = np.concatenate([lay[1] for lay in layers])[rows]
            n = np.concatenate([lay[2] for lay in layers])[rows]
            tri = np.concatenate([lay[3] for lay in layers])[rows]
        L = _LIGHT_DIR.astype(np.float32)
        lambert = np.clip(np.abs(n[:, 0] * L[0] + n[:, 1] * L[1] + n[:, 2] * L[2]), 0.0, 1.0)
        colors = np.asarray(person.colors_rgb, np.float32)[tri]
        colors *= ((0.38 + 0.62 * lambert) * 255.0)[:, None]
        return _PersonHits(sel=sel, t=t, normals=n, colors=colors)


class Renderer:
    """Renders color + depth + truth ids of one scene. Build once; render many poses.

    Fast path (``cache=True``): the static scene at the last camera pose is kept fully shaded
    (:class:`_PoseCache`); a frame casts the moving person only in the pixel tiles its triangles
    can touch and recomputes shading, depth and the edge map only where it covers (plus one pixel
    around it for the edges). ``cache=False`` renders every frame from scratch, full frame; both give
    identical frames.

    Per-frame noise: the Gaussian pixel noise of color and depth are windows of one cached block of
    ``2·H·W`` standard normals (drawn once from the seed) at per-frame random offsets; the edge
    dropouts / flying pixels and the offsets are drawn fresh from ``(seed, seq)``. Same seed and seq
    give the same frame; within a frame the noise is white, the same pixel gets an independent
    draw in another frame unless the offsets coincide.
    """

    def __init__(self, scene: Scene, seed: int = 0, cache: bool = True):
        self.scene = scene
        self.intrinsics = scene.camera.intrinsics
        self.noise = scene.noise
        self.seed = seed
        self.cache = cache
        self._dirs_cam = pixel_ray_directions(self.intrinsics).astype(np.float32)
        d = self._dirs_cam
        self._inv_ray_norm = (1.0 / np.linalg.norm(d, axis=1)).astype(np.float32)  # rotation-invariant
        tan_h, tan_v = np.tan(np.radians(np.asarray(scene.camera.depth_fov_deg) / 2.0))
        self._in_depth_fov = (np.abs(d[:, 0]) <= tan_h) & (np.abs(d[:, 1]) <= tan_v)   # NFOV depth cone
        self._person = _PersonCaster(_CellGrid(d, self.intrinsics.fx, _CELL_PX), cache)
        self._parts: list[tuple[np.ndarray, np.ndarray, int, np.ndarray]] = []   # vertices, triangles, id, color
        self._add_room()
        for obj in scene.object_truths():
            for v, f in _object_meshes(obj):
                self._add(v, f, obj.index, obj.color_rgb)
        self._scenes: dict[BodyKey, _StaticScene] = {}
        self._pose: _PoseCache | None = None
        self._noise_block: tuple[np.ndarray, np.ndarray] | None = None
        self._static_for(None)

    def _static_for(self, body: PersonBody | None) -> _StaticScene:
        """The static ray-casting scene (room + objects + the standing person's body), cached per body."""
        key = None if body is None else body.key
        if key not in self._scenes:
            if len(self._scenes) > 4:
                self._scenes.pop(next(k for k in self._scenes if k is not None))
            parts = self._parts + ([] if body is None else [(v, f, ID_PERSON, np.asarray(c, np.float32))
                                                            for v, f, c in body.parts])
            rc = o3d.t.geometry.RaycastingScene()
            for v, f, _, _ in parts:
                rc.add_triangles(_tensor(np.asarray(v, np.float32)), _tensor(np.asarray(f, np.uint32)))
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
    def _add(self, vertices: np.ndarray, triangles: np.ndarray, truth_id: int, color: Color) -> None:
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
        """World rays ``(H*W, 6)`` (origin, direction with optical z = 1) for all pixels."""
        d_cam = self._dirs_cam
        R = T_world_camera[:3, :3].astype(np.float32)
        rays = np.empty((len(d_cam), 6), dtype=np.float32)
        rays[:, :3] = T_world_camera[:3, 3].astype(np.float32)
        x, y = d_cam[:, 0], d_cam[:, 1]        # z is 1; column arithmetic beats a (N,3)@(3,3) matmul
        for k in range(3):
            rays[:, 3 + k] = x * R[k, 0] + y * R[k, 1] + R[k, 2]
        rays.flags.writeable = False
        return rays

    def _static_hits(self, rays: np.ndarray, body: "PersonBody | None") -> _Hits:
        scene, offsets, tri_ids, shaded = self._static_for(body)
        r = scene.cast_rays(_tensor(rays))
        t = r["t_hit"].numpy()
        gid = r["geometry_ids"].numpy()
        miss = gid == o3d.t.geometry.RaycastingScene.INVALID_ID
        tri = offsets[np.where(miss, 0, gid)] + r["primitive_ids"].numpy()
        tri[miss] = len(tri_ids) - 1
        return _Hits(t=t, ids=tri_ids[tri], normals=r["primitive_normals"].numpy(), colors=shaded[tri])

    def _pose_cache(self, T_world_camera: np.ndarray, body: "PersonBody | None") -> _PoseCache:
        """The static scene at this pose, shaded; kept for the next frame (a halted robot sees the same)."""
        key = (np.asarray(T_world_camera, np.float64).tobytes(), None if body is None else body.key)
        if self.cache and self._pose is not None and self._pose.key == key:
            return self._pose
        rays = self._rays(T_world_camera)
        hits = self._static_hits(rays, body)
        base_rgb = self._base_rgb(rays, hits.t, hits.colors)
        z_mm = self._z_mm(hits.t)
        valid = self._valid(rays, hits.t, hits.normals, self._in_depth_fov, self._inv_ray_norm)
        pc = self._shaded(key, rays, hits, base_rgb, z_mm, valid)
        if self.cache:
            self._pose = pc
        return pc

    # --- per-pixel model (same code for the cached static scene and the person's pixels) ----------
    @staticmethod
    def _base_rgb(rays: np.ndarray, t: np.ndarray, colors: np.ndarray) -> np.ndarray:
        """Shaded colors (per-triangle Lambert + ambient, see ``_static_for``) with a faint texture, + 0.5."""
        t = np.where(np.isfinite(t), t, np.float32(0.0))
        arg = (rays[:, 0] + rays[:, 3] * t) * np.float32(53.0)
        arg += (rays[:, 1] + rays[:, 4] * t) * np.float32(41.0)
        arg += (rays[:, 2] + rays[:, 5] * t) * np.float32(47.0)
        gain = np.sin(arg, out=arg)
        gain *= np.float32(0.05)
        gain += np.float32(1.0)
        rgb = colors * gain[:, None]
        rgb += np.float32(0.5)
        return rgb

    @staticmethod
    def _z_mm(t: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(t), t, np.float32(0.0)) * np.float32(1000.0)

    def _valid(self, rays: np.ndarray, t: np.ndarray, normals: np.ndarray, in_fov: np.ndarray,
               inv_ray_norm: np.ndarray) -> np.ndarray:
        """Depth readable: hit, in range, inside the depth FOV and not grazing."""
        cam = self.scene.camera
        valid = np.isfinite(t) & (t >= cam.depth_min_m) & (t <= cam.depth_max_m) & in_fov
        d, n = rays[:, 3:], normals
        cos_inc = np.abs(n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1] + n[:, 2] * d[:, 2]) * inv_ray_norm
        valid &= cos_inc >= np.float32(np.cos(np.radians(cam.depth_noise.grazing_deg)))
        return valid

    def _bias_sigma(self, z_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(z + bias, σ)`` in mm of the Kinect error model at depth ``z_mm``."""
        dn = self.scene.camera.depth_noise
        z_m = z_mm * np.float32(0.001)
        sigma = np.float32(dn.sigma_mm) + np.float32(dn.sigma_mm_per_m2) * z_m * z_m
        return z_mm + (np.float32(dn.bias_mm) + np.float32(dn.bias_mm_per_m) * z_m), sigma

    def _noisy_mm(self, z_mm: np.ndarray, noise: np.ndarray) -> np.ndarray:
        zb, sigma = self._bias_sigma(z_mm)
        return zb + noise * sigma

    def _edges_full(self, z_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Largest 4-neighbour depth difference and that neighbour's depth, every pixel (flat)."""
        H, W = self.intrinsics.height, self.intrinsics.width
        img = z_mm.reshape(H, W)
        best_diff = np.zeros_like(img)
        best_other = img.copy()
        full = slice(None)
        # neighbour above, below, left, right; none across the image border
        for dst, src in (((slice(1, None), full), (slice(None, -1), full)),
                         ((slice(None, -1), full), (slice(1, None), full)),
                         ((full, slice(1, None)), (full, slice(None, -1))),
                         ((full, slice(None, -1)), (full, slice(1, None)))):
            other = img[src]
            diff = np.abs(other - img[dst])
            take = diff > best_diff[dst]
            best_diff[dst] = np.where(take, diff, best_diff[dst])
            best_other[dst] = np.where(take, other, best_other[dst])
        return best_diff.ravel(), best_other.ravel()

    def _edges_at(self, z_mm: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_edges_full` at the flat pixel indices ``idx`` only."""
        H, W = self.intrinsics.height, self.intrinsics.width
        row, col = np.divmod(idx, W)
        own = z_mm[idx]
        best_diff = np.zeros_like(own)
        best_other = own.copy()
        for step, inside in ((-W, row > 0), (W, row < H - 1), (-1, col > 0), (1, col < W - 1)):
            other = z_mm[np.where(inside, idx + step, idx)]
            diff = np.abs(other - own)
            take = diff > best_diff
            best_diff = np.where(take, diff, best_diff)
            best_other = np.where(take, other, best_other)
        return best_diff, best_other

    @staticmethod
    def _to_u8(rgb: np.ndarray) -> np.ndarray:
        return np.clip(rgb, 0, 255, out=rgb).astype(np.uint8)

    @staticmethod
    def _to_u16(z_mm: np.ndarray, valid: np.ndarray) -> np.ndarray:
        valid &= z_mm > 0
        out = np.rint(np.clip(z_mm, 0, 65535, out=z_mm), out=z_mm)
        out *= valid
        return out.astype(np.uint16)

    def _noise(self) -> tuple[np.ndarray, np.ndarray]:
        """The cached block of ``2·H·W`` float32 standard normals of this seed, and it × color noise."""
        if self._noise_block is None:
            n = 2 * len(self._dirs_cam)
            unit = np.random.default_rng([self.seed, 7, 1]).standard_normal(n, dtype=np.float32)
            self._noise_block = (unit, unit * np.float32(self.scene.camera.color_noise))
        return self._noise_block

    # --- public -----------------------------------------------------------------
    def unoccluded_pixel_counts(self, T_world_camera: np.ndarray) -> np.ndarray:
        """Per object (scene order): how many pixels it would cover with nothing else in the room."""
        if not hasattr(self, "_alone"):
            self._alone = []
            for obj in self.scene.object_truths():
                rc = o3d.t.geometry.RaycastingScene()
                for v, f in _object_meshes(obj):
                    rc.add_triangles(_tensor(np.asarray(v, np.float32)), _tensor(np.asarray(f, np.uint32)))
                self._alone.append(rc)
        rays = _tensor(np.ascontiguousarray(self._rays(T_world_camera)))
        return np.array([int(np.isfinite(rc.cast_rays(rays)["t_hit"].numpy()).sum()) for rc in self._alone])

    def render_truth_ids(self, T_world_camera: np.ndarray, person: PersonMesh | None = None,
                         body: PersonBody | None = None) -> np.ndarray:
        """Per-pixel truth id ``(H, W)`` int32 (object index, ID_ROOM, ID_PERSON or ID_NONE)."""
        pc = self._pose_cache(T_world_camera, body)
        ph = self._person.hits(pc, T_world_camera, person)
        ids = pc.hits.ids.copy()
        if ph is not None:
            ids[ph.sel] = ID_PERSON
        return ids.reshape(self.intrinsics.height, self.intrinsics.width)

    def render(self, T_world_camera: np.ndarray, stamp_ns: int = 0, seq: int = 0,
               person: PersonMesh | None = None, body: PersonBody | None = None) -> RGBDFrame:
        """Color (RGB uint8) and registered depth (uint16 mm) at camera pose ``T_world_camera``.

        ``person``: moving triangles (arms, hands) cast per frame; ``body``: the standing body, cached.
        """
        intr = self.intrinsics
        H, W = intr.height, intr.width
        pc = self._pose_cache(T_world_camera, body)
        ph = self._person.hits(pc, T_world_camera, person)
        if not self.cache and ph is not None:   # from scratch: merge into full-frame arrays, shade all
            pc = self._merged(pc, ph)
            ph = None
        if self.noise:
            color, depth = self._noisy_frame(pc, ph, np.random.default_rng([self.seed, seq, 7]))
        else:
            assert pc.color_u8 is not None and pc.depth_u16 is not None, "a noise-free pose cache has its images"
            color, depth = pc.color_u8.copy(), pc.depth_u16.copy()
            if ph is not None:
                p = self._person_pixels(pc, ph)
                color[ph.sel] = self._to_u8(p["base_rgb"])
                depth[ph.sel] = self._to_u16(p["z_mm"], p["valid"])
        return RGBDFrame(stamp_ns=int(stamp_ns), color_rgb=color.reshape(H, W, 3), depth_mm=depth.reshape(H, W),
                         intrinsics=intr, seq=int(seq))

    def _person_pixels(self, pc: _PoseCache, ph: _PersonHits) -> dict[str, np.ndarray]:
        rays = pc.rays[ph.sel]
        z_mm = self._z_mm(ph.t)
        return {"base_rgb": self._base_rgb(rays, ph.t, ph.colors), "z_mm": z_mm,
                "valid": self._valid(rays, ph.t, ph.normals, self._in_depth_fov[ph.sel], self._inv_ray_norm[ph.sel])}

    def _merged(self, pc: _PoseCache, ph: _PersonHits) -> _PoseCache:
        """A full-frame pose cache with the person's hits merged in (the uncached reference path)."""
        t, normals, colors, ids = pc.hits.t.copy(), pc.hits.normals.copy(), pc.hits.colors.copy(), pc.hits.ids.copy()
        t[ph.sel], normals[ph.sel], colors[ph.sel], ids[ph.sel] = ph.t, ph.normals, ph.colors, ID_PERSON
        hits = _Hits(t=t, ids=ids, normals=normals, colors=colors)
        base_rgb = self._base_rgb(pc.rays, t, colors)
        z_mm = self._z_mm(t)
        valid = self._valid(pc.rays, t, normals, self._in_depth_fov, self._inv_ray_norm)
        return self._shaded(pc.key, pc.rays, hits, base_rgb, z_mm, valid)

    def _shaded(self, key: PoseKey, rays: np.ndarray, hits: _Hits, base_rgb: np.ndarray, z_mm: np.ndarray,
                valid: np.ndarray) -> _PoseCache:
        """The pose cache: with noise the error-model terms and edge map, without the final images."""
        zb_mm: np.ndarray | None = None
        sigma_mm: np.ndarray | None = None
        edge: np.ndarray | None = None
        color_u8: np.ndarray | None = None
        depth_u16: np.ndarray | None = None
        if self.noise:
            zb_mm, sigma_mm = self._bias_sigma(z_mm)
            edge = self._edges_full(z_mm)[0] > self.scene.camera.depth_noise.edge_threshold_mm
        else:
            color_u8, depth_u16 = self._to_u8(base_rgb.copy()), self._to_u16(z_mm.copy(), valid.copy())
        return _PoseCache(key=key, rays=rays, hits=hits, base_rgb=base_rgb, z_mm=z_mm, valid=valid, zb_mm=zb_mm,
                          sigma_mm=sigma_mm, edge=edge, color_u8=color_u8, depth_u16=depth_u16)

    def _noisy_frame(self, pc: _PoseCache, ph: _PersonHits | None,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Color with luminance noise and depth with the Kinect error model, edge dropouts and flying pixels."""
        assert pc.zb_mm is not None and pc.sigma_mm is not None and pc.edge is not None, "a noisy pose cache"
        cam = self.scene.camera
        dn = cam.depth_noise
        N = len(pc.z_mm)
        o_color, o_depth = rng.integers(0, N + 1, size=2)
        unit, scaled = self._noise()
        n_color, n_depth = scaled[o_color:o_color + N], unit[o_depth:o_depth + N]
        # color: cached static base + noise, the person's pixels replaced
        rgb = pc.base_rgb + n_color[:, None]
        z_mm, valid, edge = pc.z_mm, pc.valid.copy(), pc.edge
        if ph is not None:
            p = self._person_pixels(pc, ph)
            rgb[ph.sel] = p["base_rgb"] + n_color[ph.sel][:, None]
            z_mm = z_mm.copy()
            z_mm[ph.sel] = p["z_mm"]
            valid[ph.sel] = p["valid"]
            near = self._dilated(ph.sel)    # the edge state can change there
            edge = edge.copy()
            edge[near] = self._edges_at(z_mm, near)[0] > dn.edge_threshold_mm
        color = self._to_u8(rgb)
        # depth: noisy static, the person's pixels and flying pixels replaced
        depth = n_depth * pc.sigma_mm
        depth += pc.zb_mm
        if ph is not None:
            depth[ph.sel] = self._noisy_mm(z_mm[ph.sel], n_depth[ph.sel])
        idx = np.flatnonzero(edge)
        u = rng.random(len(idx), dtype=np.float32)
        valid[idx[u < dn.edge_invalid_probability]] = False
        fly = idx[(u >= dn.edge_invalid_probability) & (u < dn.edge_invalid_probability + dn.flying_probability)]
        w = rng.uniform(0.2, 0.8, len(fly)).astype(np.float32)
        other = self._edges_at(z_mm, fly)[1]
        z_fly = np.where(other > 0, w * z_mm[fly] + (1 - w) * other, z_mm[fly])
        depth[fly] = self._noisy_mm(z_fly, n_depth[fly])
        return color, self._to_u16(depth, valid)

    def _dilated(self, sel: np.ndarray) -> np.ndarray:
        """Flat indices of ``sel`` and its 4-neighbours."""
        H, W = self.intrinsics.height, self.intrinsics.width
        flat = np.zeros(H * W, bool)
        flat[sel] = True
        m = flat.reshape(H, W)
        d = m.copy()
        d[1:] |= m[:-1]
        d[:-1] |= m[1:]
        d[:, 1:] |= m[:, :-1]
        d[:, :-1] |= m[:, 1:]
        return np.flatnonzero(d)


# --- motion blur ------------------------------------------------------------------------------------

def exposure_flow_px(depth_mm: np.ndarray, K: np.ndarray, T_cam_start: np.ndarray, T_cam_end: np.ndarray,
                     step: int = 16) -> tuple[float, float]:
    """The image motion ``(du, dv)`` in pixels over an exposure: the median, over a grid of pixels with
    a depth reading, of where each pixel's 3D point (in the frame's camera) projects at the start and
    at the end of the exposure. ``T_cam_start`` / ``T_cam_end`` map the frame's camera to those cameras
    (pinhole projection; the lens distortion changes the motion by a few per cent at most)."""
    z = depth_mm[::step, ::step].astype(np.float64) / 1000.0
    vs, us = np.nonzero(z > 0)
    if len(us) == 0:
        return 0.0, 0.0
    u, v, zz = us * step, vs * step, z[vs, us]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    p = np.stack([(u - cx) / fx * zz, (v - cy) / fy * zz, zz], axis=1)
    ends = []
    for T in (T_cam_start, T_cam_end):
        q = transform_points(T, p)
        front = q[:, 2] > 1e-3
        ends.append((np.where(front, fx * q[:, 0] / np.where(front, q[:, 2], 1) + cx, np.nan),
                     np.where(front, fy * q[:, 1] / np.where(front, q[:, 2], 1) + cy, np.nan)))
    du, dv = ends[1][0] - ends[0][0], ends[1][1] - ends[0][1]
    ok = np.isfinite(du) & np.isfinite(dv)
    if not ok.any():
        return 0.0, 0.0
    return float(np.median(du[ok])), float(np.median(dv[ok]))


def motion_blur(color_rgb: np.ndarray, flow_px: tuple[float, float]) -> np.ndarray:
    """The color image averaged along a straight image motion of ``flow_px`` (du, dv) over the
    exposure: a line kernel of that length and direction (nothing below half a pixel). Deterministic."""
    du, dv = flow_px
    length = float(np.hypot(du, dv))
    if length < 0.5:
        return color_rgb
    n = int(np.ceil(length)) | 1                  # odd kernel size
    kernel = np.zeros((n, n), np.float32)
    c = n // 2
    for s in np.linspace(-0.5, 0.5, 2 * n + 1):   # a line through the centre, sampled finely
        kernel[int(round(c + s * dv)), int(round(c + s * du))] += 1.0
    kernel /= kernel.sum()
    return cv2.filter2D(color_rgb, -1, kernel, borderType=cv2.BORDER_REFLECT)
