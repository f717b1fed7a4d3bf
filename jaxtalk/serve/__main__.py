import sys

from jaxtalk.serve._cli import main

sys.exit(main())
