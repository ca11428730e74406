"""Build the Blender extension zip: ``python scripts/build_blender_extension.py [-o DIR] [--platform P ...]``.

The zip holds ``blender/`` (manifest, ``__init__``, ``adapter``, ``ops``) and, under
``wheels/``, the Python packages it needs, the way Blender's extension docs describe
(Blender installs the listed wheels when the extension is installed; it does not resolve
dependencies, so every one is listed):

- ``usdinbetween`` itself, built from this checkout (its default int8 model included as
  package data; the portable model is left out: it is for other engines);
- ``onnxruntime`` (the version installed here) and what it declares it needs besides numpy,
  which Blender bundles: ``flatbuffers``, ``packaging``, ``protobuf``; for each platform
  asked for (``linux-x64`` by default, also ``windows-x64``, ``macos-arm64``,
  ``macos-x64``), downloaded with ``pip download --only-binary=:all:`` for Blender's Python
  3.11 (Blender 4.2 to 5.0).

``usd-core`` and ``pygltflib`` are not bundled: the extension reads and writes Blender's own
data, never files (Blender has its own USD and glTF importers).
"""
from __future__ import annotations

import argparse
import importlib.metadata as md
import os
import re
import shutil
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
    "macos-arm64": ["macosx_13_0_arm64", "macosx_12_0_arm64", "macosx_11_0_arm64", "macosx_13_0_universal2"],
    "macos-x64": ["macosx_13_0_x86_64", "macosx_11_0_x86_64", "macosx_13_0_universal2"],
}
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


def strip_wheel(path: Path, leave_out=LEAVE_OUT) -> None:
    """Rewrite a wheel without the files in ``leave_out`` (and their RECORD lines)."""
    tmp = path.with_suffix(".tmp")
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename in leave_out:
                continue
            data = zin.read(item.filename)
            if item.filename.endswith(".dist-info/RECORD"):
                data = b"".join(l for l in data.splitlines(keepends=True)
                                if l.split(b",")[0].decode() not in leave_out)
            zout.writestr(item, data)
    os.replace(tmp, path)


def build(out_dir: Path, platforms: list[str], wheel_dir: Path | None = None) -> Path:
    bad = [p for p in platforms if p not in PLATFORMS]
    if bad:
        raise SystemExit(f"error: unknown platform {bad[0]!r}; choose from {', '.join(PLATFORMS)}")
    version = project_version()
    with tempfile.TemporaryDirectory() as td:
        wheels = Path(td) / "wheels"
        wheels.mkdir()
        _pip("wheel", "--no-deps", "-q", "-w", str(wheels), str(REPO))
        for w in wheels.glob("usdinbetween-*.whl"):
            strip_wheel(w)
        ort = md.version("onnxruntime")
        for plat in platforms:
            tags = [a for t in PLATFORMS[plat] for a in ("--platform", t)]
            args = ["download", "--no-deps", "--only-binary=:all:", "--python-version", PY, "-q", "-d", str(wheels),
                    *tags]
            if wheel_dir:
                args += ["--find-links", str(wheel_dir)]
            _pip(*args, f"onnxruntime=={ort}")
            for dep in DEPS:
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
