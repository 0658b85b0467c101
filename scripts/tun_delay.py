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
A wire with a fixed delay between two network namespaces, in user space (kernels without netem).

``python scripts/tun_delay.py --delay-ms X --ready FILE NS_A DEV_A NS_B DEV_B``
creates the tun device DEV_A in namespace NS_A and DEV_B in NS_B (they exist as
long as this process runs) and copies every IP packet of one to the other, each
held until X ms after it was read: X ms one way, in both directions, in order.
scripts/netns_loop.sh (``--link tun``) starts it and configures the addresses.
On SIGTERM or SIGINT it writes its statistics (packets per direction, how late
each packet left after its due time, ms) as JSON to ``--stats FILE`` and exits 0.
Runs at SCHED_FIFO ``--priority`` (default 75, below the realtime plant's 80)
when it may, so the delay holds on a loaded host.
"""

import argparse
import collections
import fcntl
import json
import os
import select
import signal
import struct
import threading
import time

__all__ = ['open_tun', 'DelayLine', 'main']

TUNSETIFF = 0x400454ca
IFF_TUN = 0x0001
IFF_NO_PI = 0x1000
PACKET_BYTES = 65536


def open_tun(namespace, device):
    """
    Create the tun device `device` in network namespace `namespace`; return its fd.

    The calling thread enters the namespace for the creation and returns to its own.
    """
    own = os.open('/proc/self/ns/net', os.O_RDONLY)
    target = os.open(f'/var/run/netns/{namespace}', os.O_RDONLY)
    try:
        os.setns(target, os.CLONE_NEWNET)
        fd = os.open('/dev/net/tun', os.O_RDWR)
        fcntl.ioctl(fd, TUNSETIFF, struct.pack('16sH', device.encode(), IFF_TUN | IFF_NO_PI))
    finally:
        os.setns(own, os.CLONE_NEWNET)
        os.close(own)
        os.close(target)
    return fd


class DelayLine:
    """
    One direction of the wire: packets read from `source` are written to `sink` `delay_s` later.

    Parameters
    ----------
    source, sink : int
        The tun file descriptors.
    delay_s : float
        One-way delay (s).

    """

    def __init__(self, source, sink, delay_s):
        self.source, self.sink, self.delay_s = source, sink, delay_s
        self.queue = collections.deque()
        self.ready = threading.Condition()
        self.lateness_ms = []
        self.packets = 0
        self.dropped = 0
        self.running = True

    def read_loop(self):
        """Read packets and queue them with their due time (CLOCK_MONOTONIC, s)."""
        while self.running:
            readable, _, _ = select.select([self.source], [], [], 0.2)
            if not readable:
                continue
            packet = os.read(self.source, PACKET_BYTES)
            with self.ready:
                self.queue.append((time.monotonic() + self.delay_s, packet))
                self.ready.notify()

    def write_loop(self):
        """Write each queued packet at its due time."""
        while self.running:
            with self.ready:
                while self.running and not self.queue:
                    self.ready.wait(0.2)
                if not self.queue:
                    continue
                due, packet = self.queue.popleft()
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            self.lateness_ms.append((time.monotonic() - due) * 1e3)
            try:
                os.write(self.sink, packet)
                self.packets += 1
            except OSError:  # EIO while the other device is not up yet: lost, as on a wire
                self.dropped += 1

    def stats(self):
        """Return the packets copied, those lost, and their lateness percentiles (ms)."""
        late = sorted(self.lateness_ms)
        if not late:
            return {'packets': 0, 'dropped': self.dropped}
        return {'packets': self.packets, 'dropped': self.dropped,
                'lateness_p50_ms': late[len(late) // 2],
                'lateness_p99_ms': late[min(len(late) - 1, int(len(late) * 0.99))],
                'lateness_max_ms': late[-1]}


def main():
    """Run the wire until SIGTERM or SIGINT."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--delay-ms', type=float, required=True, help='one-way delay (ms)')
    parser.add_argument('--ready', required=True, help='file written once both devices exist')
    parser.add_argument('--stats', help='JSON statistics written on exit')
    parser.add_argument('--priority', type=int, default=75, help='SCHED_FIFO priority')
    parser.add_argument('ns_a')
    parser.add_argument('dev_a')
    parser.add_argument('ns_b')
    parser.add_argument('dev_b')
    args = parser.parse_args()
    tun_a = open_tun(args.ns_a, args.dev_a)
    tun_b = open_tun(args.ns_b, args.dev_b)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
    except OSError:
        pass  # ordinary priority: the lateness statistics show what that cost
    lines = {'a_to_b': DelayLine(tun_a, tun_b, args.delay_ms / 1e3),
             'b_to_a': DelayLine(tun_b, tun_a, args.delay_ms / 1e3)}
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    threads = [threading.Thread(target=loop, daemon=True)
               for line in lines.values() for loop in (line.read_loop, line.write_loop)]
    for thread in threads:
        thread.start()
    with open(args.ready, 'w', encoding='utf-8') as handle:
        handle.write(f'{os.getpid()}\n')
    while not stop.wait(0.5):
        pass
    for line in lines.values():
        line.running = False
    for thread in threads:
        thread.join(timeout=1.0)
    if args.stats:
        with open(args.stats, 'w', encoding='utf-8') as handle:
            json.dump({'delay_ms_one_way': args.delay_ms,
                       **{name: line.stats() for name, line in lines.items()}},
                      handle, indent=2)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
