"""``python -m piezoavc``: the same CLI as the ``piezoavc`` console script."""

from piezoavc.cli import main

if __name__ == "__main__":
    main()
