"""Building a talking head from ordinary video: tracking, alignment, stabilisation, viseme choice.

An optional extra (``pip install 'jaxtalk[capture]'``, which brings dlib-bin and
face-recognition-models); the core of jaxtalk never imports it. See `jaxtalk.capture.build` and
``python -m jaxtalk.capture build --help``.
"""
