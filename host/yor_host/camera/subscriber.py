"""The latest image of a camera's image topic (the camera process's
:class:`~yor_host.camera.process.ImagePublisher`, or a ``yor sim --cameras`` camera), kept by a
thread: what ``yor record`` and the simulator's recording demo take their frames' images from."""

from __future__ import annotations

import threading
import time
from typing import Any

__all__ = ["ImageSubscriber"]


class ImageSubscriber:
    """The latest image of one camera's image topic, kept by a thread (``latest``: (H, W, 3)
    uint8 or None before the first)."""

    def __init__(self, name: str, url: str) -> None:
        import zmq

        from yor_host.camera.process import IMAGE_TOPIC

        self.name, self.url = name, url
        self.latest: Any = None
        self.received_at = 0.0  # time.monotonic() of the latest
        self.received = 0
        sock: Any = zmq.Context.instance().socket(zmq.SUB)
        sock.linger = 0
        sock.rcvhwm = 4
        sock.setsockopt(zmq.SUBSCRIBE, IMAGE_TOPIC)
        sock.connect(url)
        self._sock = sock
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"yor-image-{name}",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from yor_host.camera.process import decode_image

        while not self._stop.is_set():
            if not self._sock.poll(50):
                continue
            frames = self._sock.recv_multipart()
            try:
                _, img = decode_image(frames)
            except (ValueError, KeyError, TypeError, IndexError):
                continue  # not an image message: skipped
            self.latest, self.received_at = img, time.monotonic()
            self.received += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sock.close(linger=0)
