"""``python -m jaxtalk.head show PATH --out sheet.png``: a contact sheet of a head's visemes
(`jaxtalk.head.main`)."""

import sys

from jaxtalk.head._cli import main

if __name__ == "__main__":
    sys.exit(main())
