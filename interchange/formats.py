"""Read and write clips by file extension: BVH, UsdSkel (USD) and glTF 2.0.

``read_clip(path, **opts)`` and ``write_clip(clip, path, template=None, **opts)`` pick
the module from the extension (case-insensitive); options go to the format's own
reader or writer (``read_usd(skeleton_path=, animation=)``, ``read_gltf(animation=,
fps=)``, ``write_usd(variations=, animation_name=)``, ``write_gltf(variations=,
animation_name=)``, ``write_bvh(channels=, precision=)``).

``list_animations(path)`` names every animation of a file (``animation=`` on read picks one
by name); ``split_animation("walk.glb:Run")`` parses the command line's ``FILE:NAME``.

A file whose content is not what its extension says is refused with a message naming
what the content looks like. A ``template`` of another format family than the output
is ignored (the output is then written standalone); BVH takes no template.
"""
from __future__ import annotations

import re
from pathlib import Path

from .clip import Clip
from .errors import InputError
from .fileio import check_not_input

BVH_EXTENSIONS = (".bvh",)
USD_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz")
GLTF_EXTENSIONS = (".gltf", ".glb", ".vrma")   # .vrma: VRM Animation (a GLB)
FBX_EXTENSIONS = (".fbx",)          # read only
READ_EXTENSIONS = BVH_EXTENSIONS + USD_EXTENSIONS + GLTF_EXTENSIONS + FBX_EXTENSIONS
WRITE_EXTENSIONS = (".bvh", ".usd", ".usda", ".usdc", ".gltf", ".glb", ".vrma")


def family(path) -> str | None:
    """'bvh', 'usd', 'gltf' or 'fbx' from the extension, else None."""
    ext = Path(path).suffix.lower()
    if ext in BVH_EXTENSIONS:
        return "bvh"
    if ext in USD_EXTENSIONS:
        return "usd"
    if ext in GLTF_EXTENSIONS:
        return "gltf"
    if ext in FBX_EXTENSIONS:
        return "fbx"
    return None


def sniff(head: bytes) -> str | None:
    """What the first bytes of a file look like: 'glb', 'usdc', 'usdz' (or another zip),
    'usda', 'bvh', 'json' (glTF is JSON), 'fbx' (binary), 'fbx-ascii', or None."""
    h = head.lstrip(b"\xef\xbb\xbf")
    s = h.lstrip()
    if h.startswith(b"glTF"):
        return "glb"
    if h.startswith(b"PXR-USDC"):
        return "usdc"
    if h.startswith(b"PK\x03\x04"):
        return "usdz"
    if s.startswith(b"#usda"):
        return "usda"
    if s[:9].upper() == b"HIERARCHY":
        return "bvh"
    if s.startswith(b"{"):
        return "json"
    if h.startswith(b"Kaydara FBX Binary"):
        return "fbx"
    if s.startswith(b"; FBX"):
        return "fbx-ascii"
    return None


_DESCRIBE = {"glb": "it looks like a binary glTF (.glb)", "usdc": "it looks like a binary USD (.usdc)",
             "usdz": "it looks like a zip archive (.usdz?)", "usda": "it looks like a text USD (.usda)",
             "bvh": "it looks like a BVH file", "json": "it looks like JSON (.gltf?)",
             "fbx": "it looks like a binary FBX file", "fbx-ascii": "it looks like an ASCII FBX file"}


def describe_content(head: bytes) -> str:
    """A short phrase for error messages: what the content looks like."""
    kind = sniff(head)
    if kind:
        return _DESCRIBE[kind]
    if not head:
        return "it is empty"
    return "its content is not recognised"


def _head(path: Path, n: int = 64) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None


def _check_content(path: Path, fam: str) -> None:
    head = _head(path)
    kind = sniff(head)
    expected = {"bvh": {"bvh"}, "usd": {"usda", "usdc", "usdz"}, "gltf": {"glb", "json"}, "fbx": {"fbx", "fbx-ascii"}}[fam]
    ext = path.suffix.lower()
    if ext == ".usda":
        expected = {"usda"}
    elif ext == ".usdc":
        expected = {"usdc"}
    elif ext == ".usdz":
        expected = {"usdz"}
    elif ext == ".usd":
        expected = {"usda", "usdc"}
    elif ext in (".glb", ".vrma"):
        expected = {"glb"}
    elif ext == ".gltf":
        expected = {"json"}
    if kind not in expected:
        raise InputError(f"{path}: the extension says {ext} but {describe_content(head)}; check the file or rename it")


# DCC and engine formats this tool does not read, and how to get a clip it does read
_DCC_EXTENSIONS = frozenset((".ma", ".mb", ".blend", ".max", ".c3d", ".uasset", ".anim"))
_EXPORT_HINT = (" (export the clip as glTF .glb or USD: Blender, Maya, Unreal and Unity have glTF or USD exporters; "
                "MotionBuilder and mocap tools write BVH)")


def _readable(path) -> tuple[Path, str]:
    """The path and format family of an input file that exists and whose content fits its
    extension; InputError otherwise."""
    p = Path(path)
    fam = family(p)
    if fam is None:
        hint = _EXPORT_HINT if p.suffix.lower() in _DCC_EXTENSIONS else ""
        raise InputError(f"{path}: unsupported file type {p.suffix or '(no extension)'!r}; "
                         f"expected one of {', '.join(READ_EXTENSIONS)}{hint}")
    if not p.is_file():
        raise InputError(f"{path}: no such file")
    _check_content(p, fam)
    return p, fam


def read_clip(path, **opts) -> Clip:
    """Read a clip from a .bvh, .usd/.usda/.usdc/.usdz, .gltf/.glb or (binary) .fbx file."""
    p, fam = _readable(path)
    if fam != "usd" and opts.pop("skeleton_path", None) is not None:   # it raised a TypeError traceback (QA)
        raise InputError(f"{path}: --skeleton picks a Skeleton prim of a USD stage; a {fam} file has one skeleton "
                         "(glTF: pick the animation with --animation)")
    if fam == "bvh":
        from .bvh import read_bvh
        animation = opts.pop("animation", None)
        if animation is not None and str(animation) not in (p.stem, "0"):
            raise InputError(f"{path}: no animation named {str(animation)!r}; a BVH file holds one animation "
                             f"({p.stem!r})")
        return _in_range(read_bvh(path, **opts), path)
    if fam == "usd":
        from .usd import read_usd
        return _in_range(read_usd(path, **opts), path)
    if fam == "fbx":
        from .fbx import read_fbx
        return _in_range(read_fbx(path, **opts), path)
    from .gltf import read_gltf
    return _in_range(read_gltf(path, **opts), path)


def _in_range(clip: Clip, path) -> Clip:
    """Every reader's result in centimetres within the value limit, whatever the file's units
    and scales composed into it (1e12 m in a glTF node would make an output no reader takes)."""
    import numpy as np
    from . import limits
    for what, a in (("bone offset", clip.skeleton.offsets[None]), ("translation", clip.positions)):
        bad = ~(np.abs(a) <= limits.MAX_ABS_VALUE)           # NaN too
        if bad.any():
            t, j, _ = np.argwhere(bad)[0]
            where = "" if what == "bone offset" else f" on frame {t}"
            raise InputError(f"{path}: joint {clip.skeleton.names[j][:80]!r} has a {what}{where} of "
                             f"{float(np.abs(a[t, j]).max()):g} cm, beyond +-{limits.MAX_ABS_VALUE:g} (the limit)")
    return clip


def list_animations(path) -> tuple[list[str], int | None]:
    """The names of the animations in a file, and the index of the one read by default
    (glTF: the first; USD: the SkelAnimation bound to the Skeleton, None when none is;
    BVH: the file's one clip, named after the file)."""
    p, fam = _readable(path)
    if fam == "bvh":
        return [p.stem], 0
    if fam == "usd":
        from .usd import animation_names
        return animation_names(path)
    if fam == "fbx":
        from .fbx import animation_names
        return animation_names(path)
    from .gltf import animation_names
    return animation_names(path)


def split_animation(spec: str) -> tuple[str, str | None]:
    """``FILE:NAME`` -> (FILE, NAME) when FILE has a clip file's extension; else (spec, None).
    A drive letter (``C:\\x.glb``) is not taken for a name."""
    spec = str(spec)
    # the first clip extension followed by ':' ends the file: a take name may hold ':' itself
    # (Maya's 'Character1:Take 001'; the last ':' split it inside the name)
    exts = "|".join(re.escape(e[1:]) for e in sorted(READ_EXTENSIONS, key=len, reverse=True))
    m = re.search(rf"\.(?:{exts}):", spec, flags=re.IGNORECASE)
    if m and m.end() < len(spec):
        head, tail = spec[:m.end() - 1], spec[m.end():]
        if Path(tail).suffix.lower() not in READ_EXTENSIONS:
            return head, tail
    return spec, None


def check_variations(path, k: int) -> None:
    """Refuse K > 1 variations into a format that holds one animation (BVH)."""
    if k > 1 and family(Path(path)) == "bvh":
        raise InputError(f"{path}: a BVH file holds one animation, not {k} variations: write .usda (a variant set) "
                         "or .glb (one animation each)")


def write_clip(clip: Clip, path, template=None, **opts) -> None:
    """Write a clip by the output's extension. ``template`` (the original input) is
    passed on when it is of the same family (USD or glTF) and ignored otherwise."""
    p = Path(path)
    fam = family(p)
    ext = p.suffix.lower()
    if fam is None or ext not in WRITE_EXTENSIONS:
        hint = (" (.usdz packages are read, not written: write .usda or .usdc, which can sublayer the package, and "
                "package it with UsdUtils.CreateNewUsdzPackage)") if ext == ".usdz" else (
            " (FBX is read, not written: write .glb or .usd, which Unreal, Unity, Maya and Blender import)"
            if ext in FBX_EXTENSIONS else
            " (write .glb or .usd and import that into your DCC or engine)" if ext in _DCC_EXTENSIONS else "")
        raise InputError(f"{path}: cannot write {ext or '(no extension)'!r}; expected one of "
                         f"{', '.join(WRITE_EXTENSIONS)}{hint}")
    src = clip.source if clip.source and Path(clip.source).exists() else None
    check_not_input(p, template, src)
    if template is not None and family(template) != fam:
        template = None
    if fam == "bvh":
        check_variations(path, len(opts.get("variations") or ()))
        from .bvh import write_bvh
        return write_bvh(clip, path, **{k: v for k, v in opts.items() if k != "variations"})
    if fam == "usd":
        from .usd import write_usd
        return write_usd(clip, path, template=template, **opts)
    from .gltf import write_gltf
    return write_gltf(clip, path, template=template, **opts)
