import sys

from jaxtalk.render._cli import main

sys.exit(main())
