"""``python -m jaxtalk.serve.load``: the load test of a running server (`jaxtalk.serve.loadtest`
holds it; this module is its command)."""

import sys

from jaxtalk.serve.loadtest import main

if __name__ == "__main__":
    sys.exit(main())
