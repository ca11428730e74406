"""``python -m usdinbetween.train <command>``: bench, train, export."""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {
        "bench": "usdinbetween.train.bench",
        "train": "usdinbetween.train.loop",
        "export": "usdinbetween.train.export",
    }
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in commands:
        out = sys.stdout if argv and argv[0] in ("-h", "--help") else sys.stderr
        if argv and argv[0] not in ("-h", "--help"):
            print(f"error: unknown command {argv[0]!r}", file=out)
        print("usage: python -m usdinbetween.train {bench,train,export} ...\n"
              "  bench   the LaFAN1 benchmark (L2Q / L2P / NPSS) of the baselines and a model on a split's test windows\n"
              "  train   train the generator (a run directory resumes from its checkpoint)\n"
              "  export  a checkpoint as the runtime's ONNX model\n"
              "each command's own --help lists its options", file=out)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    import importlib
    from usdinbetween.interchange.errors import UsdInbetweenError
    mod = importlib.import_module(commands[argv[0]])
    from usdinbetween.interchange import fileio
    fileio.cleanup_on_sigterm()          # a run stopped while saving leaves no temporary file
    try:
        return int(mod.main(argv[1:]) or 0)
    except UsdInbetweenError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:            # the trainer has saved its checkpoint and said so
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
