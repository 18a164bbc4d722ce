"""``python -m piezoavc``: the same CLI as the ``piezoavc`` console script."""

from piezoavc.cli import run

if __name__ == "__main__":
    run()
