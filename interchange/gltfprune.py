"""Dropping the accessors and buffer views a rewritten glTF animation left behind.

When a fill replaces an animation of the user's file, the replaced samplers' accessors
(and their buffer views and bytes) are no longer referenced: the Khronos validator reports
each as ``UNUSED_OBJECT`` and the file keeps the old key data. :func:`drop_unused` removes
such objects, renumbers every reference the glTF 2.0 core (and the extensions listed in
:data:`KNOWN`) makes to accessors and buffer views, and rewrites the single buffer with
only the bytes of the views that remain.

Only the candidates given are dropped (what the writer orphaned, never the user's own
unused objects), only when nothing else references them, and nothing at all is dropped
when the file uses an extension that might reference accessors or buffer views in a way
not known here.
"""
from __future__ import annotations

# Extensions whose references to accessors / buffer views are handled here, or which make none.
KNOWN = frozenset({
    "KHR_draco_mesh_compression", "EXT_mesh_gpu_instancing", "KHR_mesh_quantization", "KHR_texture_transform",
    "KHR_texture_basisu", "EXT_texture_webp", "EXT_texture_avif", "KHR_lights_punctual", "KHR_materials_variants",
    "KHR_animation_pointer", "KHR_xmp_json_ld", "KHR_materials_emissive_strength", "KHR_materials_unlit",
    "KHR_materials_clearcoat", "KHR_materials_ior", "KHR_materials_iridescence", "KHR_materials_sheen",
    "KHR_materials_specular", "KHR_materials_transmission", "KHR_materials_volume", "KHR_materials_anisotropy",
    "KHR_materials_dispersion", "KHR_materials_pbrSpecularGlossiness",
    # VRM avatars: nodes, meshes, morph targets, materials and textures, no accessors or views
    "VRM", "VRMC_vrm", "VRMC_springBone", "VRMC_node_constraint", "VRMC_materials_mtoon",
})


def _dicts(items):
    return [x for x in (items or []) if isinstance(x, dict)]


def _accessor_slots(g: dict):
    """(container, key) of every accessor reference."""
    for mesh in _dicts(g.get("meshes")):
        for prim in _dicts(mesh.get("primitives")):
            attrs = prim.get("attributes")
            if isinstance(attrs, dict):
                yield from ((attrs, k) for k in list(attrs))
            if "indices" in prim:
                yield prim, "indices"
            for t in _dicts(prim.get("targets")):
                yield from ((t, k) for k in list(t))
    for skin in _dicts(g.get("skins")):
        if "inverseBindMatrices" in skin:
            yield skin, "inverseBindMatrices"
    for anim in _dicts(g.get("animations")):
        for s in _dicts(anim.get("samplers")):
            for k in ("input", "output"):
                if k in s:
                    yield s, k
    for node in _dicts(g.get("nodes")):
        inst = (node.get("extensions") or {}).get("EXT_mesh_gpu_instancing") if isinstance(node.get("extensions"), dict) else None
        if isinstance(inst, dict) and isinstance(inst.get("attributes"), dict):
            yield from ((inst["attributes"], k) for k in list(inst["attributes"]))


def _view_slots(g: dict):
    """(container, key) of every buffer-view reference."""
    for acc in _dicts(g.get("accessors")):
        if "bufferView" in acc:
            yield acc, "bufferView"
        sparse = acc.get("sparse")
        if isinstance(sparse, dict):
            for part in ("indices", "values"):
                p = sparse.get(part)
                if isinstance(p, dict) and "bufferView" in p:
                    yield p, "bufferView"
    for im in _dicts(g.get("images")):
        if "bufferView" in im:
            yield im, "bufferView"
    for mesh in _dicts(g.get("meshes")):
        for prim in _dicts(mesh.get("primitives")):
            ext = prim.get("extensions")
            draco = ext.get("KHR_draco_mesh_compression") if isinstance(ext, dict) else None
            if isinstance(draco, dict) and "bufferView" in draco:
                yield draco, "bufferView"


def _drop(g: dict, key: str, slots, unused: set[int]) -> None:
    """Remove ``g[key][i]`` for ``i`` in ``unused`` and renumber the references."""
    items = g.get(key) or []
    new_index, n = {}, 0
    for i in range(len(items)):
        if i not in unused:
            new_index[i] = n
            n += 1
    for holder, k in list(slots(g)):
        v = holder[k]
        if isinstance(v, int) and v in new_index:
            holder[k] = new_index[v]
    g[key] = [x for i, x in enumerate(items) if i not in unused]
    if not g[key]:
        del g[key]


def _referenced(g: dict, slots) -> set[int]:
    return {v for holder, k in slots(g) if isinstance(v := holder[k], int)}


def drop_unused(g: dict, data: bytes, candidates) -> bytes:
    """Drop the accessors in ``candidates`` that nothing references any more, then the
    buffer views only they used; returns the buffer rewritten without the dropped views'
    bytes (``g``'s buffer views are renumbered and re-offset in place; one buffer, 0).
    A file with an extension outside :data:`KNOWN` is left as it is."""
    used_ext = set(g.get("extensionsUsed") or []) | set(g.get("extensionsRequired") or [])
    if used_ext - KNOWN:
        return data
    cand = {int(c) for c in candidates if isinstance(c, int)}
    n_acc = len(g.get("accessors") or [])
    unused_acc = {c for c in cand if 0 <= c < n_acc} - _referenced(g, _accessor_slots)
    if not unused_acc:
        return data
    accessors = g.get("accessors") or []
    view_cand = set()
    for c in unused_acc:
        acc = accessors[c]
        view_cand |= {holder[k] for holder, k in _view_slots({"accessors": [acc]}) if isinstance(holder[k], int)}
    _drop(g, "accessors", _accessor_slots, unused_acc)
    unused_views = view_cand - _referenced(g, _view_slots)
    _drop(g, "bufferViews", _view_slots, unused_views)
    # the buffer again, only the views that remain, each 4-byte aligned (the largest component)
    out = bytearray()
    for bv in g.get("bufferViews") or []:
        start, length = int(bv.get("byteOffset", 0)), int(bv["byteLength"])
        out.extend(b"\x00" * (-len(out) % 4))
        bv["byteOffset"] = len(out)
        out.extend(data[start:start + length])
    out.extend(b"\x00" * (-len(out) % 4))
    return bytes(out)
