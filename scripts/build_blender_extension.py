"""Build the Blender extension zip: ``python scripts/build_blender_extension.py [-o DIR] [--platform P ...]``.

The zip holds ``blender/`` (manifest, ``__init__``, ``adapter``, ``ops``) and, under
``wheels/``, the Python packages it needs, the way Blender's extension docs describe
(Blender installs the listed wheels when the extension is installed; it does not resolve
dependencies, so every one is listed):

- ``usdinbetween`` itself, a pure-Python wheel written from this checkout by the layout in
  ``pyproject.toml`` (its default int8 model included as package data; the portable model
  is left out: it is for other engines);
- ``onnxruntime`` (the version installed here) and what it declares it needs besides numpy,
  which Blender bundles: ``flatbuffers``, ``packaging``, ``protobuf``; for each platform
  asked for (``linux-x64`` by default, also ``windows-x64`` and ``macos-arm64``),
  downloaded with ``pip download --only-binary=:all:`` for Blender's Python
  3.11 (Blender 4.2 to 5.0).

``usd-core`` and ``pygltflib`` are not bundled: the extension reads and writes Blender's own
data, never files (Blender has its own USD and glTF importers).
"""
from __future__ import annotations

import argparse
import importlib.metadata as md
import os
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "blender"
FILES = ("__init__.py", "adapter.py", "ops.py")
PY = "3.11"
PLATFORMS = {   # Blender platform -> pip platform tags
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_15_0_arm64", "macosx_14_0_arm64", "macosx_13_0_arm64", "macosx_12_0_arm64",
                    "macosx_11_0_arm64"],
}   # onnxruntime ships no Intel macOS wheels any more (1.2x), so there is no macos-x64
DEPS = ("flatbuffers", "packaging", "protobuf")
LEAVE_OUT = ("usdinbetween/runtime/models/default-portable.onnx",)


def project_version() -> str:
    m = re.search(r'^version\s*=\s*"([^"]+)"', (REPO / "pyproject.toml").read_text(), re.M)
    return m.group(1) if m else "0.0.0"


def _pip(*args) -> None:
    r = subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True, text=True)
    if r.returncode != 0:
        tail = (r.stderr or r.stdout).strip().splitlines()[-3:]
        raise SystemExit(f"error: pip {' '.join(args[:2])} failed: {' / '.join(tail)}")


def project_wheel(dest: Path, leave_out=LEAVE_OUT) -> Path:
    """The pure-Python wheel of this checkout, written directly from ``pyproject.toml``'s
    package-dir / packages / package-data (no build backend run: fast, nothing written into
    the checkout), without the files in ``leave_out``."""
    import base64
    import fnmatch
    import hashlib
    import tomllib
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())
    proj, st = cfg["project"], cfg["tool"]["setuptools"]
    name, version = proj["name"], proj["version"]
    files = {}                                  # path in the wheel -> source file
    for pkg in st["packages"]:
        src = REPO / st["package-dir"][pkg]
        dst = pkg.replace(".", "/")
        globs = ["*.py"] + st.get("package-data", {}).get(pkg, [])
        for f in sorted(src.rglob("*")):
            rel = f.relative_to(src).as_posix()
            if f.is_file() and "__pycache__" not in rel and any(fnmatch.fnmatch(rel, g) for g in globs) \
                    and (f.suffix != ".py" or "/" not in rel) and f"{dst}/{rel}" not in leave_out:
                files[f"{dst}/{rel}"] = f
    info = f"{name}-{version}.dist-info"
    meta = [f"Metadata-Version: 2.1", f"Name: {name}", f"Version: {version}",
            f"Summary: {proj.get('description', '')}", f"Requires-Python: {proj.get('requires-python', '')}"]
    meta += [f"Requires-Dist: {d}" for d in proj.get("dependencies", [])]
    extra = {f"{info}/METADATA": "\n".join(meta) + "\n",
             f"{info}/WHEEL": "Wheel-Version: 1.0\nGenerator: build_blender_extension\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
             f"{info}/top_level.txt": f"{name}\n"}
    out = dest / f"{name}-{version}-py3-none-any.whl"
    record = []
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        def put(arc, data: bytes):
            z.writestr(zipfile.ZipInfo(arc, date_time=(2020, 1, 1, 0, 0, 0)), data, zipfile.ZIP_DEFLATED)
            h = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
            record.append(f"{arc},sha256={h},{len(data)}")
        for arc, f in files.items():
            put(arc, f.read_bytes())
        for arc, text in extra.items():
            put(arc, text.encode())
        record.append(f"{info}/RECORD,,")
        z.writestr(zipfile.ZipInfo(f"{info}/RECORD", date_time=(2020, 1, 1, 0, 0, 0)), "\n".join(record) + "\n",
                   zipfile.ZIP_DEFLATED)
    return out


def build(out_dir: Path, platforms: list[str], wheel_dir: Path | None = None) -> Path:
    bad = [p for p in platforms if p not in PLATFORMS]
    if bad:
        raise SystemExit(f"error: unknown platform {bad[0]!r}; choose from {', '.join(PLATFORMS)}")
    version = project_version()
    with tempfile.TemporaryDirectory() as td:
        wheels = Path(td) / "wheels"
        wheels.mkdir()
        project_wheel(wheels)
        for plat in platforms:
            tags = [a for t in PLATFORMS[plat] for a in ("--platform", t)]
            args = ["download", "--no-deps", "--only-binary=:all:", "--python-version", PY, "-q", "-d", str(wheels),
                    *tags]
            if wheel_dir:
                args += ["--find-links", str(wheel_dir)]
            for dep in ("onnxruntime", *DEPS):     # the versions installed here, else the newest
                _pip(*args, f"{dep}=={md.version(dep)}" if _installed(dep) else dep)
        names = sorted(p.name for p in wheels.glob("*.whl"))
        manifest = (SRC / "blender_manifest.toml").read_text()
        manifest = re.sub(r'^version = ".*"$', f'version = "{version}"', manifest, flags=re.M)
        manifest = re.sub(r"^wheels = \[\]$", "wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in names) + "]\n"
                          + "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]", manifest, flags=re.M)
        out_dir.mkdir(parents=True, exist_ok=True)
        suffix = "" if len(platforms) > 1 else f"-{platforms[0]}"
        out = out_dir / f"usdinbetween_blender-{version}{suffix}.zip"
        fd, tmp = tempfile.mkstemp(suffix=".zip", dir=out_dir)
        os.close(fd)
        try:
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("blender_manifest.toml", manifest)
                for f in FILES:
                    z.write(SRC / f, f)
                for n in names:
                    z.write(wheels / n, f"wheels/{n}", compress_type=zipfile.ZIP_STORED)
            os.replace(tmp, out)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
    return out


def _installed(dist: str) -> bool:
    try:
        md.version(dist)
        return True
    except md.PackageNotFoundError:
        return False


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--out-dir", default=str(REPO / "dist"), help="where the zip goes (default: dist/)")
    ap.add_argument("--platform", action="append", default=None, choices=sorted(PLATFORMS),
                    help="Blender platform to bundle wheels for (repeatable; default linux-x64)")
    ap.add_argument("--wheels-from", default=None, help="a folder of wheels to use besides the package index")
    a = ap.parse_args(argv)
    out = build(Path(a.out_dir), a.platform or ["linux-x64"], Path(a.wheels_from) if a.wheels_from else None)
    print(f"{out} ({out.stat().st_size / 1e6:.1f} MB): install with Edit > Preferences > Get Extensions > "
          f"Install from Disk, or `blender --command extension install-file -r user_default {out.name}`")
    return 0


if __name__ == "__main__":
    sys.exit(main())
