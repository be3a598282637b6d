"""``python -m tinyplaces.cli``: the same as the ``tinyplaces`` command."""

from tinyplaces.cli import main

if __name__ == "__main__":
    main()
