"""The runtime works where PyTorch cannot be imported, and never imports it: every module
of interchange/ and runtime/ is imported with torch blocked, then the runtime is run."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import importlib.abc, sys

    class BlockTorch(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                raise ImportError("torch is blocked in this test")
            return None

    sys.meta_path.insert(0, BlockTorch())
    try:
        import torch  # noqa: F401
    except ImportError:
        pass
    else:
        raise SystemExit("the torch blocker does not work")

    import pkgutil, importlib
    import numpy as np
    import usdinbetween.interchange, usdinbetween.interchange.rigmap, usdinbetween.runtime
    # every module of interchange/ and runtime/, imported with torch blocked
    imported = []
    for pkg in (usdinbetween.interchange, usdinbetween.interchange.rigmap, usdinbetween.runtime):
        for m in pkgutil.iter_modules(pkg.__path__, pkg.__name__ + "."):
            importlib.import_module(m.name)
            imported.append(m.name)
    assert len(imported) >= 20 and "usdinbetween.interchange.formats" in imported, imported
    import usdinbetween.runtime.bench
    import usdinbetween.runtime.canonical
    import usdinbetween.runtime.footik
    from usdinbetween.interchange import quat
    from usdinbetween.interchange.clip import Clip
    from usdinbetween.interchange.skeleton import lafan1
    from usdinbetween.runtime.inbetween import Inbetweener, onnx_generator
    from usdinbetween.runtime.stepper import Stepper

    model = sys.argv[1]
    T = 41
    t = np.arange(T) / 30.0
    ang = 0.3 * np.sin(2 * np.pi * 0.7 * t[:, None, None] + np.arange(22 * 3).reshape(1, 22, 3))
    rot = quat.from_euler(ang, "zyx")
    root = np.stack([100 * t, 90 + 0 * t, 20 * t], -1)
    st = Stepper(model)
    h = st.start(rot[:10], root[:10], rot[40], root[40], 30, sigma=0.5, seed=0)
    poses = [st.step(h) for _ in range(30)]
    assert all(np.isfinite(p.root).all() for p in poses)
    keys = np.zeros(T, dtype=bool)
    keys[:10] = True
    keys[40] = True
    out, report = Inbetweener(stepper=st).fill(Clip.from_root(lafan1(), rot, root, fps=30, keys=keys))
    assert np.isfinite(out.rotations).all()
    g = onnx_generator(model)
    r, p = g(rot[None, :10], root[None, :10], rot[None, 40], root[None, 40], 30)
    assert r.shape == (1, 30, 22, 4)
    assert "torch" not in sys.modules, sorted(m for m in sys.modules if m.startswith("torch"))
    assert not any(m.startswith("usdinbetween.train") for m in sys.modules)
    print("runtime ok without torch")
""")


@pytest.fixture
def any_model(request, contract_model):
    """The tiny exported generator when torch is here to build it, else a contract graph."""
    try:
        return request.getfixturevalue("tiny_onnx")
    except pytest.skip.Exception:
        return contract_model("notorch")


def test_runtime_runs_without_torch(any_model, tmp_path):
    env = dict(os.environ)   # PYTHONPATH kept: it may point at the checkout under test
    res = subprocess.run([sys.executable, "-c", SCRIPT, str(any_model)], capture_output=True, text=True,
                         env=env, cwd=tmp_path, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "runtime ok without torch" in res.stdout
