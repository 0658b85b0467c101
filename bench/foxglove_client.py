# Copyright 2026 The dob_servo Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
A Foxglove WebSocket viewer in a thread: what the Foxglove app does with a live view.

It connects with the ``websockets`` client (subprotocol ``foxglove.sdk.v1``, or
the older ``foxglove.websocket.v1``), waits for the server's ``advertise``,
sends a ``subscribe`` op for each channel of the topics asked for, and keeps the
binary ``Message Data`` frames (opcode 1, subscription id uint32, log time
uint64, then the payload; all little-endian) until its deadline or the server
closes. Used by ``bench/bench_foxglove.py`` and ``test/test_live_view_ros.py``.

As a process (``python bench/foxglove_client.py --port P``), it collects until
SIGTERM and then prints ``{topic: messages received}`` as one JSON line:
``bench_foxglove.py`` runs the viewer so, apart from its own process, at a
scheduling priority of its choice.
"""

import argparse
import json
import signal
import struct
import sys
import threading
import time

__all__ = ['FoxgloveViewer', 'MESSAGE_DATA', 'SUBPROTOCOLS']

SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
#: Opcode of a binary Message Data frame, and its header (opcode, subscription, log time).
MESSAGE_DATA = 1
_HEADER = struct.Struct('<BIQ')


class FoxgloveViewer(threading.Thread):
    """
    Subscribe to a Foxglove WebSocket server's channels and collect their messages.

    Parameters
    ----------
    port : int
        The server's port on 127.0.0.1 (retried until it listens).
    deadline : float
        ``time.monotonic()`` at which to stop (may be moved while running).
    topics : collection of str, optional
        The topics to subscribe to; every advertised one if None.

    Attributes
    ----------
    subprotocol : str or None
        The subprotocol the server chose.
    channels : dict
        ``{subscription id: advertised channel}``.
    frames : list of (int, int, bytes)
        ``(subscription id, log time ns, payload)`` in arrival order.
    error : Exception or None
        What stopped the thread, if not its deadline or the server's close.

    """

    def __init__(self, port, deadline, topics=None):
        super().__init__(daemon=True)
        self.port, self.deadline = port, deadline
        self.topics = None if topics is None else set(topics)
        self.subprotocol = None
        self.channels = {}
        self.frames = []
        self.error = None

    def run(self):
        """Connect, subscribe and collect until the deadline."""
        try:
            self._run()
        except Exception as error:  # noqa: BLE001 - reported by the caller
            self.error = error

    def _connect(self):
        from websockets.sync.client import connect
        while time.monotonic() < self.deadline:
            try:
                return connect(f'ws://127.0.0.1:{self.port}', subprotocols=SUBPROTOCOLS,
                               max_size=None, open_timeout=2.0)
            except OSError:
                time.sleep(0.1)
        raise ConnectionError(f'no WebSocket server on port {self.port}')

    def _run(self):
        from websockets.exceptions import ConnectionClosed
        with self._connect() as ws:
            self.subprotocol = ws.subprotocol
            while time.monotonic() < self.deadline:
                try:
                    frame = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                except ConnectionClosed:
                    return
                if isinstance(frame, str):
                    self._on_json(ws, json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    _, subscription, log_time = _HEADER.unpack_from(frame)
                    self.frames.append((subscription, log_time, bytes(frame[_HEADER.size:])))

    def _on_json(self, ws, message):
        if message.get('op') != 'advertise':
            return
        wanted = []
        for channel in message['channels']:
            if self.topics is None or channel['topic'] in self.topics:
                number = len(self.channels) + 1
                self.channels[number] = channel
                wanted.append({'id': number, 'channelId': channel['id']})
        if wanted:
            ws.send(json.dumps({'op': 'subscribe', 'subscriptions': wanted}))

    def received(self, topic):
        """Return the payloads received on `topic`, in arrival order."""
        numbers = {n for n, channel in self.channels.items() if channel['topic'] == topic}
        return [payload for number, _, payload in self.frames if number in numbers]


def main(argv=None):
    """Collect every topic until SIGTERM, then print the messages received per topic."""
    parser = argparse.ArgumentParser(description='Foxglove WebSocket viewer (bench)')
    parser.add_argument('--port', type=int, required=True)
    parser.add_argument('--timeout', type=float, default=600.0, help='longest run (s)')
    opts = parser.parse_args(argv)
    viewer = FoxgloveViewer(opts.port, time.monotonic() + opts.timeout)

    def stop(*_):
        viewer.deadline = time.monotonic()
    signal.signal(signal.SIGTERM, stop)
    viewer.start()
    while viewer.is_alive():
        viewer.join(timeout=0.2)
    if viewer.error is not None:
        print(json.dumps({'error': repr(viewer.error)}), flush=True)
        return 1
    print(json.dumps({channel['topic']: len(viewer.received(channel['topic']))
                      for channel in viewer.channels.values()}), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
