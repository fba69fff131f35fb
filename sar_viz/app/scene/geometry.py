"""Geometry the scene draws, as plain numpy arrays and GLB bytes (no viser; unit-tested).

Circles and polylines as line segments, the terrain's height-field mesh and its baked
hillshade, vertex-coloured meshes as GLB, the candidate puck, and the candidates' score scale.
"""

from __future__ import annotations

import io
import json
import struct

import numpy as np
import trimesh

CIRCLE_SEGMENTS = 48
HILLSHADE_LIGHT = (-0.5, 0.5, 0.7071)
"""Direction towards the light of the baked hillshade (from the north-west, 45 deg up, the
cartographic convention)."""
HILLSHADE_EXAGGERATION = 3.0
"""Vertical exaggeration of the normals the hillshade uses (gentle relief still shows)."""
SCORE_LOW_PERCENTILE = 10.0
"""Candidate colours and sizes span this percentile of the scores to their maximum: a few
heavily penalised candidates (untraversable, far) would otherwise squash all others together."""


def circle_segments(radius_m: float, n: int = CIRCLE_SEGMENTS) -> np.ndarray:
    """A horizontal circle around the origin as line segments, shape (n, 2, 3)."""
    angles = np.linspace(0.0, 2.0 * np.pi, n + 1)
    ring = np.stack([radius_m * np.cos(angles), radius_m * np.sin(angles), np.zeros(n + 1)], 1)
    return np.stack([ring[:-1], ring[1:]], axis=1)


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(K, 3) polyline -> (K - 1, 2, 3) segments; a single point gives one zero-length segment."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 2:
        pts = np.repeat(pts[:1] if len(pts) else np.zeros((1, 3)), 2, axis=0)
    return np.stack([pts[:-1], pts[1:]], axis=1)


def subsample_stride(n: int, cap: int) -> int:
    """The stride that keeps at most `cap` of `n` grid points along an axis."""
    return max(1, int(np.ceil(n / cap)))


def grid_mesh(xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (ny * nx, 3) and triangle faces of a height field z (ny, nx)."""
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.stack([gx.ravel(), gy.ravel(), np.asarray(z, dtype=np.float64).ravel()], 1)
    idx = np.arange(len(ys) * len(xs)).reshape(len(ys), len(xs))
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return vertices, faces


def hillshade(xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Brightness factor per grid vertex (ny, nx): 1 on flat ground, brighter on slopes facing
    `HILLSHADE_LIGHT`, darker away from it (Lambert on exaggerated normals, clipped)."""
    z = np.asarray(z, dtype=np.float64) * HILLSHADE_EXAGGERATION
    if z.shape[0] < 2 or z.shape[1] < 2:
        return np.ones_like(z)
    dz_dy, dz_dx = np.gradient(z, ys, xs)
    normals = np.stack([-dz_dx, -dz_dy, np.ones_like(z)], -1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    light = np.asarray(HILLSHADE_LIGHT) / np.linalg.norm(HILLSHADE_LIGHT)
    lambert = normals @ light
    shade: np.ndarray = np.clip(1.0 + 0.8 * (lambert - light[2]), 0.55, 1.2)
    return shade


def shade(rgb: np.ndarray, xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Data colours times the baked hillshade of the surface they are drawn on."""
    shaded = rgb.astype(np.float64) * hillshade(xs, ys, z)[..., None]
    out: np.ndarray = np.clip(np.rint(shaded), 0, 255).astype(np.uint8)
    return out


def unlit_glb(vertices: np.ndarray, faces: np.ndarray, rgb: np.ndarray) -> bytes:
    """A vertex-coloured triangle mesh as GLB bytes with an unlit material
    (KHR_materials_unlit: three.js draws it with MeshBasicMaterial, no per-pixel lighting).

    Unlit because the colours carry data: they stay exactly the legend's (shape comes from the
    baked `hillshade`), and a software renderer skips the lighting of every terrain pixel.
    """
    pos = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    col = np.ascontiguousarray(rgb, dtype=np.uint8).reshape(-1, 3)
    col = np.ascontiguousarray(np.concatenate([col, np.full((len(col), 1), 255, np.uint8)], 1))
    idx = np.ascontiguousarray(faces, dtype=np.uint32).reshape(-1)
    blobs = [pos.tobytes(), col.tobytes(), idx.tobytes()]
    offsets = np.cumsum([0] + [len(b) for b in blobs]).tolist()
    binary = b"".join(blobs)
    gltf = {
        "asset": {"version": "2.0", "generator": "sar_viz"},
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "COLOR_0": 1},
                                    "indices": 2, "material": 0, "mode": 4}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1],
                                                "metallicFactor": 0.0, "roughnessFactor": 1.0},
                       "doubleSided": True, "extensions": {"KHR_materials_unlit": {}}}],
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": offsets[0], "byteLength": len(blobs[0]),
             "target": 34962},
            {"buffer": 0, "byteOffset": offsets[1], "byteLength": len(blobs[1]),
             "target": 34962},
            {"buffer": 0, "byteOffset": offsets[2], "byteLength": len(blobs[2]),
             "target": 34963}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3",
             "min": pos.min(0).tolist() if len(pos) else [0, 0, 0],
             "max": pos.max(0).tolist() if len(pos) else [0, 0, 0]},
            {"bufferView": 1, "componentType": 5121, "normalized": True, "count": len(col),
             "type": "VEC4"},
            {"bufferView": 2, "componentType": 5125, "count": len(idx), "type": "SCALAR"}],
    }
    text = json.dumps(gltf, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (struct.pack("<III", 0x46546C67, 2, total)
            + struct.pack("<II", len(text), 0x4E4F534A) + text
            + struct.pack("<II", len(binary), 0x004E4942) + binary)


def glb_bytes(mesh: trimesh.Trimesh) -> bytes:
    """A trimesh mesh exported as GLB."""
    with io.BytesIO() as buf:
        mesh.export(buf, file_type="glb")
        data: bytes = buf.getvalue()
        return data


def puck_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A unit-radius, unit-height cylinder standing on z = 0 (scaled per candidate)."""
    puck = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=8)
    puck.apply_translation((0.0, 0.0, 0.5))
    return np.asarray(puck.vertices), np.asarray(puck.faces)


def score_range(score: np.ndarray) -> tuple[float, float]:
    """(low, high) of the candidate colour / size scale: the `SCORE_LOW_PERCENTILE`-th
    percentile of the finite scores to their maximum ((0, 1) when there are none)."""
    finite = np.asarray(score, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    if not finite.size:
        return 0.0, 1.0
    return float(np.percentile(finite, SCORE_LOW_PERCENTILE)), float(finite.max())
