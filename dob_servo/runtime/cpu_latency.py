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
A CPU wake-up latency request through Linux PM QoS (``/dev/cpu_dma_latency``).

While a process holds the file open with a value written to it, the cpuidle
governor keeps every CPU out of idle states whose exit latency exceeds that
value (in microseconds); closing the file drops the request. With 0 an idle
CPU polls instead of halting, so a sleeping thread wakes at once: this is what
``cyclictest`` does by default. On a virtual machine it matters most, as a
halted vCPU wakes only when the host schedules it again. Measured on this
project's 2-CPU VM (``bench/bench_timer_floor.py``), the plant's stepping loop
alone, without ROS, missed 0.62 % of its 1-ms deadlines with a p99 period error
of 0.30 ms; holding 0 made that 0.013 % and 0.025 ms.

The price is power: the CPUs poll while idle, so top shows them busy.
Writing the file needs root (or a udev rule giving the user access); without
it the request is skipped with a reason, and the node carries on.
"""

import os
import struct

__all__ = ['CPU_DMA_LATENCY', 'CpuLatencyRequest']

#: The Linux PM QoS device for the CPU wake-up latency bound.
CPU_DMA_LATENCY = '/dev/cpu_dma_latency'


class CpuLatencyRequest:
    """
    Hold a CPU wake-up latency bound for as long as the object is open.

    Parameters
    ----------
    microseconds : int
        Largest idle-state exit latency allowed, in us (0: poll, never halt);
        negative: request nothing.
    path : str
        The PM QoS device (a plain file in tests).

    Attributes
    ----------
    held : bool
        Whether the request is in force.
    status : str
        One line for the log: what was requested and whether it holds.

    Examples
    --------
    >>> with CpuLatencyRequest(0) as request:  # doctest: +SKIP
    ...     print(request.status)
    cpu_dma_latency held at 0 us

    """

    def __init__(self, microseconds, path=CPU_DMA_LATENCY):
        self.microseconds = int(microseconds)
        self.path = path
        self._fd = None
        self.held = False
        if self.microseconds < 0:
            self.status = 'cpu_dma_latency: no request (system default)'
            return
        try:
            self._fd = os.open(path, os.O_WRONLY)
            os.write(self._fd, struct.pack('=i', self.microseconds))
        except OSError as error:
            self.close()
            self.status = (f'cpu_dma_latency: could not request {self.microseconds} us '
                           f'({error.strerror}: {path}); wake-ups keep the system default')
            return
        self.held = True
        self.status = f'cpu_dma_latency held at {self.microseconds} us'

    def close(self):
        """Drop the request (idempotent)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        self.held = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
