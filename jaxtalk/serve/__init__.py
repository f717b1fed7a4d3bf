"""``python -m jaxtalk.serve``: the talking head live in a browser, and an HTTP API for it.

Type a sentence in the page and the video starts playing while its later frames are still being
made, with the phones and visemes drawn under it as they are spoken.

- `Service`: the configured heads and voices, one jitted `jaxtalk.render.Synthesiser` per head
  and mode shared by every request, a pool of render threads and a bounded queue.
- `create_app`: the Starlette (ASGI) app over a service: the page and the API (``/api/render``,
  ``/api/stream``, ``/api/heads``, ``/api/voices``, ``/api/health``). It runs on any ASGI server;
  the command line uses uvicorn.
- `Limits`: characters of text, bytes of an upload, workers and queue.
- `jaxtalk.serve.loadtest`: a load test of a running server (``python -m jaxtalk.serve.load``).

Needs the ``serve`` extra: ``pip install "jaxtalk[serve]"``.
"""

from jaxtalk.serve._app import create_app as create_app
from jaxtalk.serve._service import Busy as Busy
from jaxtalk.serve._service import FieldError as FieldError
from jaxtalk.serve._service import Limits as Limits
from jaxtalk.serve._service import Service as Service
from jaxtalk.serve._service import Upload as Upload
from jaxtalk.serve._stream import MIME as MIME
from jaxtalk.serve._stream import Fragments as Fragments
