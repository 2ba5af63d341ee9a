"""The ``dobdrive`` command: a thin layer over the Python API, one module per command.

``main`` is imported lazily so that ``dobdrive --help`` and input errors answer at once.
"""


def main(argv=None) -> int:
    """Run the ``dobdrive`` command line (see :mod:`dobdrive.scenarios.cli.main`)."""
    from dobdrive.scenarios.cli.main import main as run

    return run(argv)
