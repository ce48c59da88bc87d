"""``python -m foldwing_core``: the ``foldwing`` command line (foldwing_core/cli.py)."""
from .cli import main
if __name__ == "__main__":
    raise SystemExit(main())
