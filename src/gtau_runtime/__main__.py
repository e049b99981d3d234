"""``python -m gtau_runtime``: the ``gtau`` command line (``gtau_runtime.cli``), e.g.
``python -m gtau_runtime build-c [--geometry FILE]`` to compile a geometry's C libraries."""

import sys

from gtau_runtime.cli import main

if __name__ == "__main__":
    sys.exit(main())
