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

"""The PM QoS request writes a native int32 and holds it while open; failures are survivable."""

import os
import struct

from dob_servo.runtime.cpu_latency import CPU_DMA_LATENCY, CpuLatencyRequest


def test_request_writes_int32_and_holds_until_closed(tmp_path):
    device = tmp_path / 'cpu_dma_latency'
    device.write_bytes(b'')
    with CpuLatencyRequest(7, path=str(device)) as request:
        assert request.held, f'not held: {request.status}'
        assert request._fd is not None, 'the file must stay open: closing drops the request'
        assert struct.unpack('=i', device.read_bytes()) == (7,), \
            f'the kernel reads a native int32 of microseconds, got {device.read_bytes()!r}'
        assert request.status == 'cpu_dma_latency held at 7 us', request.status
    assert not request.held and request._fd is None, 'leaving the block must drop the request'
    request.close()  # idempotent


def test_negative_requests_nothing(tmp_path):
    device = tmp_path / 'cpu_dma_latency'
    device.write_bytes(b'')
    request = CpuLatencyRequest(-1, path=str(device))
    assert not request.held and device.read_bytes() == b'', 'a negative value must not write'
    assert 'no request' in request.status, request.status


def test_unwritable_device_is_reported_not_raised(tmp_path):
    missing = tmp_path / 'no' / 'cpu_dma_latency'
    request = CpuLatencyRequest(0, path=str(missing))
    assert not request.held, 'a request that failed must not claim to hold'
    assert str(missing) in request.status and 'could not request 0 us' in request.status, \
        request.status


def test_real_device_when_permitted():
    """On this Linux machine as root the real device takes the request."""
    if not os.access(CPU_DMA_LATENCY, os.W_OK):
        request = CpuLatencyRequest(0)
        assert not request.held and 'could not request' in request.status, request.status
        return
    with CpuLatencyRequest(0) as request:
        assert request.held, request.status
