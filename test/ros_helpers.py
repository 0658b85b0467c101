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
Run the real dob_servo executables as processes over DDS, and watch them from rclpy.

:class:`NodeProcess` starts one executable in its own session (process group)
with its output in a log file and stops it by that group's id. :class:`Probe`
is this process's rclpy node on its own context: it collects every
``/servo/controller_state`` sample and calls the nodes' parameter services
(what ``ros2 param set`` calls). :class:`Loop` starts the four nodes of
one experiment with the package's params files plus an override file, which
the offline simulator reads too (:meth:`Loop.experiment`).
"""

import ast
import fcntl
import functools
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

from dob_servo.core.config import experiment_files, experiment_from_files
from dob_servo.core.timing_rules import host_stall
from dob_servo.wire.topics import CONTROLLER_STATE, CONTROLLER_STATE_FIELDS, PLANT_STATE
from dob_servo.wire.topics import PLANT_STATE_FIELDS
import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
from stall_probe import StallWitnesses  # noqa: E402, I100

#: Domains :func:`private_domain` picks from when ROS_DOMAIN_ID is not set (Fast DDS: <= 232).
FREE_DOMAINS = range(200, 233)
_DOMAIN_LOCKS = []


def private_domain(environ=os.environ, candidates=FREE_DOMAINS, lock_dir=None):
    """
    Return the DDS domain of this test process.

    ``ROS_DOMAIN_ID`` when the environment sets it (scripts/test.sh exports one
    per run); otherwise the first of `candidates` whose lock file this process
    can hold (``flock``, released when the process ends), so that two test runs
    at once never share a domain.

    Parameters
    ----------
    environ : mapping
        The environment to read ``ROS_DOMAIN_ID`` from.
    candidates : iterable of int
        Domains to try, in order.
    lock_dir : str or Path, optional
        Where the lock files are (the system's temporary directory by default).

    Returns
    -------
    int
        The domain id.

    """
    if environ.get('ROS_DOMAIN_ID', '').strip():
        return int(environ['ROS_DOMAIN_ID'])
    lock_dir = Path(lock_dir or tempfile.gettempdir())
    for domain in candidates:
        handle = open(lock_dir / f'dob_servo_test_domain_{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _DOMAIN_LOCKS.append(handle)  # held until this process ends
        return domain
    raise RuntimeError(f'every test domain {candidates} is in use; set ROS_DOMAIN_ID')


#: The DDS domain of every node and probe of this test process.
DOMAIN = private_domain()
REPO = Path(__file__).resolve().parents[1]
VENV = Path(os.environ.get('DOB_SERVO_VENV', REPO / '.venv'))
BIN = VENV / 'bin'
#: Where ``ros2 run dob_servo <exe>`` looks (``<prefix>/lib/<package>/<exe>``).
ROS2_RUN_DIR = VENV / 'lib' / 'dob_servo'
FIELD = {name: index for index, name in enumerate(CONTROLLER_STATE_FIELDS)}
PLANT = {name: index for index, name in enumerate(PLANT_STATE_FIELDS)}
NODES = ('plant', 'controller', 'reference', 'disturbance')
#: Upper bound (s) of a wait for a node or a sample: a loaded host may need tens of
#: seconds for what takes a fraction of one on an idle one. Never a timing.
PATIENCE = 60.0
#: Seconds without an answer after which a parameter request is sent again (Probe._result).
RESEND_AFTER = 5.0
#: Keep-last depth of the test's readers (messages), more than any run here sends.
PROBE_DEPTH = 10_000
#: At most this many host stalls (a witness saw them) may be left out of a judged run,
MAX_HOST_STALLS = 3
#: and they and their recovery at most this share of its judged time.
MAX_LEFT_OUT_SHARE = 0.10
#: A loop's |y| may be at most this much (share) better than the offline best case
#: (issue 18's plausibility rule for a DOB amplitude), and
BEST_CASE_MARGIN = 0.10
#: the disturbance the plant applied must fit the commanded amplitude within this share.
DISTURBANCE_TOLERANCE = 0.05


def deep_servo_qos():
    """
    Return a reliable, volatile QoS with a queue deeper than any run here, for the test's readers.

    A keep-last reader drained by a test thread slower than the loop (a loaded
    host) must not overwrite samples it has not taken yet. Volatile, so that it
    matches the realtime writers (volatile) as well as the lockstep ones
    (transient-local); the readers exist before the nodes start.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile

    from dob_servo.runtime.messages import SERVO_QOS
    return QoSProfile(history=SERVO_QOS.history, depth=PROBE_DEPTH,
                      reliability=SERVO_QOS.reliability, durability=DurabilityPolicy.VOLATILE)


def node_env(**extra):
    """Return the environment of a node process: private domain, localhost only."""
    env = dict(os.environ)
    env.update({'ROS_DOMAIN_ID': str(DOMAIN), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'PYTHONUNBUFFERED': '1', 'RCUTILS_COLORIZED_OUTPUT': '0'})
    env.update(extra)
    return env


class NodeProcess:
    """
    One executable in its own process group, output (stdout + stderr) to a log file.

    Parameters
    ----------
    name : str
        Label for messages.
    exe : str or Path
        The executable (``.venv/bin/plant``, ``.venv/lib/dob_servo/plant`` ...).
    ros_args : list of str
        Arguments after ``--ros-args``.
    log_dir : Path
    env : dict, optional
        Variables set on top of :func:`node_env`'s.

    """

    def __init__(self, name, exe, ros_args, log_dir, env=None):
        self.name = name
        self.log_path = Path(log_dir) / f'{name}.log'
        self._log = open(self.log_path, 'w', encoding='utf-8')
        self.proc = subprocess.Popen([str(exe), '--ros-args', *ros_args],
                                     env=node_env(**(env or {})),
                                     stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self.pid = self.proc.pid

    def poll(self):
        """Return the exit code, or None while running."""
        return self.proc.poll()

    def send(self, signum):
        """Send `signum` to the node's process group (nothing if it is gone)."""
        try:
            os.killpg(self.pid, signum)
        except ProcessLookupError:
            pass

    def wait(self, timeout):
        """Wait for the exit and return the code; kill the group and raise on timeout."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f'{self.name} did not exit within {timeout} s:\n'
                                 f'{self.output()}') from None

    def stop(self, signum=signal.SIGINT, timeout=PATIENCE):
        """Signal the group (if still running) and return the exit code."""
        if self.proc.poll() is None:
            self.send(signum)
        return self.wait(timeout)

    def kill(self):
        """SIGKILL the group and reap it."""
        self.send(signal.SIGKILL)
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            pass

    def output(self):
        """Return everything the node printed so far."""
        self._log.flush()
        return self.log_path.read_text(encoding='utf-8', errors='replace')

    def close(self):
        """Kill if still running and close the log."""
        if self.proc.poll() is None:
            self.kill()
        self._log.close()


class Probe:
    """
    This test process's rclpy node (own context, spun in a thread).

    Collects ``/servo/controller_state`` rows into :attr:`rows` (a list of
    tuples, arrival order) and calls the parameter services of the nodes
    (``/controller`` by default).
    """

    def __init__(self, name='dob_servo_test_probe'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter_client import AsyncParameterClient
        from std_msgs.msg import Float64MultiArray

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=DOMAIN)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.rows = []
        self._lock = threading.Lock()
        self.sub = self.node.create_subscription(Float64MultiArray, CONTROLLER_STATE,
                                                 self._on_state, deep_servo_qos())
        self._client_class = AsyncParameterClient
        self._clients = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.02)

    def _on_state(self, msg):
        with self._lock:
            self.rows.append(tuple(msg.data))

    def reset(self):
        """Forget the collected rows."""
        with self._lock:
            self.rows = []

    def count(self):
        """Return how many rows have arrived."""
        with self._lock:
            return len(self.rows)

    def states(self):
        """Return the rows as an array (n, len(CONTROLLER_STATE_FIELDS)), sorted by t."""
        with self._lock:
            rows = list(self.rows)
        data = np.array(rows, dtype=float).reshape(-1, len(CONTROLLER_STATE_FIELDS))
        return data[np.argsort(data[:, FIELD['t']], kind='stable')]

    def wait_for(self, predicate, timeout, what, processes=()):
        """Poll `predicate()` until true; fail with `what` and the logs if a process dies."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            for proc in processes:
                if proc.poll() is not None:
                    raise AssertionError(f'{proc.name} exited ({proc.poll()}) while waiting '
                                         f'for {what}:\n{proc.output()}')
            time.sleep(0.01)
        raise AssertionError(f'timed out after {timeout} s waiting for {what}')

    def _result(self, send, timeout, what):
        """
        Send a request (``send()`` returns its future) and return its answer.

        No answer within RESEND_AFTER s sends it again (these requests are idempotent):
        rmw_fastrtps drops a response whose reader the server has not matched within
        100 ms (``rmw_send_response``), which happens beside a busy loop on a loaded host.
        """
        end = time.monotonic() + timeout
        sent = 0
        while True:
            future, sent = send(), sent + 1
            resend = min(end, time.monotonic() + RESEND_AFTER)
            while not future.done() and time.monotonic() < resend:
                time.sleep(0.005)
            if future.done() or time.monotonic() >= end:
                break
        assert future.done(), f'{what}: no answer within {timeout} s ({sent} requests)'
        return future.result()

    def client(self, node):
        """Return the parameter client of `node` (its services ready)."""
        if node not in self._clients:
            self._clients[node] = self._client_class(self.node, node)
        client = self._clients[node]
        assert client.wait_for_services(timeout_sec=PATIENCE), \
            f'the /{node} parameter services did not appear within {PATIENCE} s'
        return client

    def set_parameters(self, values, atomically=False, timeout=PATIENCE, node='controller'):
        """
        Set parameters through /<node>/set_parameters[_atomically] (``ros2 param set``).

        Returns
        -------
        list of rcl_interfaces.msg.SetParametersResult
            One per parameter (one in all when `atomically`).

        """
        from rclpy.parameter import Parameter
        client = self.client(node)
        parameters = [Parameter(name, value=value) for name, value in values.items()]
        if atomically:
            return [self._result(lambda: client.set_parameters_atomically(parameters), timeout,
                                 f'set_parameters_atomically {values}').result]
        return list(self._result(lambda: client.set_parameters(parameters), timeout,
                                 f'set_parameters {values}').results)

    def get_parameters(self, names, timeout=PATIENCE, node='controller'):
        """Return ``{name: value}`` of `node`'s parameters (get_parameters service)."""
        from rclpy.parameter import parameter_value_to_python
        client = self.client(node)
        response = self._result(lambda: client.get_parameters(list(names)), timeout,
                                f'get_parameters {names}')
        return {name: parameter_value_to_python(value)
                for name, value in zip(names, response.values)}

    def publisher_count(self):
        """Return how many publishers of /servo/controller_state are matched."""
        return self.sub.get_publisher_count()

    def close(self):
        """Stop spinning, destroy the node and shut the context down."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


class PlantTopics:
    """The probe's readers of /joint_states (stamp ns, effort[0]) and /servo/plant_state rows."""

    def __init__(self, probe):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from dob_servo.runtime.messages import stamp_to_ns
        from dob_servo.wire.topics import JOINT_STATES, PLANT_STATE
        self.node = probe.node
        self.joint_states = []
        self.plant_states = []
        qos = deep_servo_qos()
        self.subs = [
            self.node.create_subscription(
                JointState, JOINT_STATES,
                lambda m: self.joint_states.append((stamp_to_ns(m.header.stamp), m.effort[0])),
                qos),
            self.node.create_subscription(
                Float64MultiArray, PLANT_STATE, lambda m: self.plant_states.append(list(m.data)),
                qos)]

    def efforts(self):
        """Return ``{step k: effort[0]}`` of the joint states (1 kHz stamps)."""
        return {round(ns / 1_000_000): effort for ns, effort in self.joint_states}

    def rows(self):
        """Return the plant states as an array sorted by t."""
        data = np.array(self.plant_states, dtype=float).reshape(-1, len(PLANT_STATE_FIELDS))
        return data[np.argsort(data[:, PLANT['t']], kind='stable')]

    def close(self):
        """Destroy the two readers."""
        for sub in self.subs:
            self.node.destroy_subscription(sub)


class Loop:
    """
    The four nodes of one experiment: controller, reference, disturbance, then the plant.

    Parameters
    ----------
    probe : Probe
    workdir : Path
        Logs and the override params file go here.
    experiment, variant : str
        A paper experiment (``config/experiments``) and ``pid`` / ``pid_dob``.
    overrides : dict, optional
        ``{node: {parameter: value}}`` written as a params file that comes last,
        for the nodes and for :meth:`experiment` alike.
    extra_args : dict, optional
        ``{node: [ros args]}`` for one node only (e.g. ``['-p', 'peer_timeout:=1.0']``),
        not seen by the simulator.
    exe_dir : Path, optional
        Where the executables are (``.venv/bin`` by default).
    composed : bool, optional
        Run the four nodes as one ``servo`` process (``nodes['plant']``, named
        ``servo``); every node's extra arguments go to it.

    """

    def __init__(self, probe, workdir, experiment, variant, overrides=None, extra_args=None,
                 exe_dir=BIN, composed=False):
        self.probe = probe
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.files = [str(p) for p in experiment_files(experiment, variant)]
        if overrides:
            path = self.workdir / 'overrides.yaml'
            path.write_text(yaml.safe_dump(
                {f'/{node}': {'ros__parameters': params} for node, params in overrides.items()}),
                encoding='utf-8')
            self.files.append(str(path))
        self.name = f'{experiment}/{variant}'
        self.extra_args = extra_args or {}
        self.exe_dir = Path(exe_dir)
        self.composed = composed
        self.gate = None
        self.nodes = {}

    def ros_args(self, node, defaults=()):
        """Return the --ros-args of `node`: every params file, `defaults`, its extra arguments."""
        args = []
        for path in self.files:
            args += ['--params-file', path]
        return args + list(defaults) + list(self.extra_args.get(node, ()))

    def experiment(self):
        """Return the ExperimentConfig the offline simulator runs for the same files."""
        return experiment_from_files(self.files, name=self.name)

    def start(self, timeout=PATIENCE):
        """Start the peers, wait until the probe sees the controller, then start the plant."""
        self.probe.reset()
        plant_defaults = ['-p', 'wait_for_subscribers:=1', '-p', 'wait_for_clock_subscribers:=3']
        if self.composed:
            # One process, no peer to wait for before the plant: the plant waits for a
            # reader of its state in the probe instead (the gate), created once the probe's
            # controller-state reader sees the servo: a composed lockstep run of 1000 steps
            # beside two CPU hogs was over before that reader matched, and it got 795.
            from rclpy.qos import QoSProfile, ReliabilityPolicy
            from std_msgs.msg import Float64MultiArray
            args = self.ros_args('plant', plant_defaults + ['-p', 'wait_for_state_subscribers:=1'])
            for node in ('controller', 'reference', 'disturbance'):
                args += self.extra_args.get(node, ())
            self.nodes['plant'] = NodeProcess('servo', self.exe_dir / 'servo', args,
                                              self.workdir)
            self.probe.wait_for(lambda: self.probe.publisher_count() > 0, timeout,
                                'the controller state publisher', self.nodes.values())
            self.gate = self.probe.node.create_subscription(
                Float64MultiArray, PLANT_STATE, lambda msg: None,
                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
            return self
        for node in ('controller', 'reference', 'disturbance'):
            self.nodes[node] = NodeProcess(node, self.exe_dir / node, self.ros_args(node),
                                           self.workdir)
        self.probe.wait_for(lambda: self.probe.publisher_count() > 0, timeout,
                            'the controller state publisher', self.nodes.values())
        self.nodes['plant'] = NodeProcess('plant', self.exe_dir / 'plant',
                                          self.ros_args('plant', plant_defaults), self.workdir)
        return self

    def run(self, timeout=120.0):
        """Start, wait for the plant to finish (exit 0), stop the peers; return the states."""
        self.start()
        code = self.nodes['plant'].wait(timeout)
        assert code == 0, f'{self.name}: plant exited with {code}:\n{self.logs()}'
        return self.finish()

    def finish(self, steps=None, timeout=PATIENCE):
        """Wait until `steps` rows (default: the plant's step count) arrived; return them."""
        steps = self.experiment().plant.steps() if steps is None else steps
        self.probe.wait_for(lambda: self.probe.count() >= steps, timeout,
                            f'{steps} controller states (have {self.probe.count()})')
        return self.probe.states()

    def finish_answered(self, timeout=PATIENCE):
        """
        Realtime: stop the peers once the plant has ended; return the states answered.

        The realtime controller answers the newest joint state: one state for each
        it answered, the plant's steps less those it skipped (its closing summary).
        """
        self.stop()
        skipped = summary_faults(self.nodes['controller'].output(),
                                 'controller')['skipped_joint_states']
        return self.finish(self.experiment().plant.steps() - skipped, timeout)

    def stop(self, signum=signal.SIGINT, timeout=30.0):
        """Signal every node still running; return ``{node: exit code}``."""
        running = [proc for proc in self.nodes.values() if proc.poll() is None]
        for proc in running:
            proc.send(signum)
        return {name: proc.wait(timeout) for name, proc in self.nodes.items()}

    def logs(self):
        """Return the output of every node, labelled."""
        return '\n'.join(f'--- {name} ---\n{proc.output()}' for name, proc in self.nodes.items())

    def close(self):
        """Kill whatever still runs (by process group) and close the logs."""
        for proc in self.nodes.values():
            proc.close()
        if self.gate is not None:
            self.probe.node.destroy_subscription(self.gate)
            self.gate = None


class CpuHogs:
    """`count` CPU-bound child processes (``while 1: pass``), killed by their PIDs on exit."""

    def __init__(self, count=2):
        self.count = count
        self.procs = []

    def __enter__(self):
        for _ in range(self.count):
            self.procs.append(subprocess.Popen([sys.executable, '-c', 'while 1: pass'],
                                               stdin=subprocess.DEVNULL,
                                               start_new_session=True))
        return self

    def __exit__(self, *exc):
        for proc in self.procs:
            try:
                os.kill(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
        return False

    def alive(self):
        """Return True while every hog still runs."""
        return all(proc.poll() is None for proc in self.procs)


class Recorder:
    """
    The real recorder process for a test's record: every sample of `topics`, reliably.

    A reader in the test process falls behind a fast loop on a loaded host and
    loses samples; the recorder does not, and exits 1 on any the middleware
    reports lost (issue 12 req 4). ``start()`` returns once it is up (its
    ``ready_file``), ``stop()`` ends it with SIGINT and returns its exit code,
    ``states(topic_fields)`` reads the bag back as rows.
    """

    def __init__(self, workdir, topics=(CONTROLLER_STATE, PLANT_STATE)):
        self.bag = Path(workdir) / 'bag'
        self.ready = Path(workdir) / 'recorder.ready'
        self.proc = NodeProcess('recorder', BIN / 'recorder', [
            '-p', f'output:={self.bag}', '-p', f"topics:=[{', '.join(topics)}]",
            '-p', "parameter_nodes:=['']", '-p', f'ready_file:={self.ready}',
            '-p', 'ready_publishers:=0'], workdir)

    def start(self, probe):
        """Wait until the recorder is up; return self."""
        probe.wait_for(self.ready.exists, PATIENCE, 'the recorder', [self.proc])
        return self

    def stop(self):
        """Stop it with SIGINT (the bag closed); return its exit code."""
        return self.proc.stop()

    def run(self):
        """Return the bag as ``dob_servo.bag.series.RunData``."""
        from dob_servo.bag.series import load_run
        return load_run(str(self.bag))

    def controller_states(self):
        """Return the recorded controller states as rows (CONTROLLER_STATE_FIELDS), by t."""
        controller = self.run().controller
        rows = np.column_stack([controller[name] for name in CONTROLLER_STATE_FIELDS])
        return rows[np.argsort(rows[:, FIELD['t']], kind='stable')]

    def plant_states(self):
        """Return the recorded plant states as rows (PLANT_STATE_FIELDS), by t."""
        plant = self.run().plant
        rows = np.column_stack([plant[name] for name in PLANT_STATE_FIELDS])
        return rows[np.argsort(rows[:, PLANT['t']], kind='stable')]

    def output(self):
        """Return what the recorder printed."""
        return self.proc.output()

    def close(self):
        """Kill it if still running."""
        self.proc.close()


class Stalls:
    """
    The steps of a recorded loop whose |y| is judged: all but the host's stalls.

    A step is stale when the command the plant applied is older than `stale_after`,
    or there is none (NaN: the watchdog zeroed u), once the first command came. A
    run of stale steps is a stall, over the span from `stale_after` before its first
    step to its last one. A stall is the host's only when a witness saw it
    (``dob_servo.core.timing_rules.host_stall``): then it and the `recovery` after it
    are left out. A stall no witness saw (of the controller, the link, the delay
    line) is judged like every other step.

    Parameters
    ----------
    t : numpy.ndarray
        The plant's step times (s).
    command_t : numpy.ndarray
        The stamp of the command applied at each step (s), NaN where none was.
    stale_after : float
        Age (s) past which a command is a stall's.
    recovery : float
        Time (s) the loop gets to bring y back after a host stall.
    step_ns : numpy.ndarray
        When each step was published (CLOCK_MONOTONIC ns; :func:`plant_step_ns`).
    witness_gaps : dict
        ``{cpu: gaps}`` of the run's witnesses (:class:`Witnesses`).

    """

    def __init__(self, t, command_t, stale_after, recovery, step_ns, witness_gaps):
        started = np.cumsum(np.isfinite(command_t)) > 0
        #: Steps whose command is stale or missing (NaN compares false).
        self.stale = started & ~(t - command_t <= stale_after)
        edges = np.flatnonzero(np.diff(np.r_[False, self.stale, False].astype(int)))
        #: (first, last) step index of each stall, and whether a witness saw it.
        self.stalls = [(a, b - 1, host_stall(witness_gaps, step_ns[a] - stale_after * 1e9,
                                             step_ns[b - 1]))
                       for a, b in zip(edges[::2], edges[1::2])]
        host = np.zeros(t.size, dtype=bool)
        for first, last, seen in self.stalls:
            host[first:last + 1] = seen
        last_host = np.maximum.accumulate(np.where(host, t, -np.inf))
        #: Steps outside the host's stalls and more than `recovery` after the last one.
        self.judged = t - last_host > recovery
        self._t = t
        self._dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0

    def host_stalls(self, after=-np.inf):
        """Return how many stalls a witness saw, of those ending after `after` (s)."""
        return sum(1 for _, last, seen in self.stalls if seen and self._t[last] > after)

    def left_out(self, within):
        """Return the time (s) left out among the steps `within` (a boolean mask)."""
        return float(np.sum(within & ~self.judged)) * self._dt

    def describe(self, after=-np.inf):
        """Name the stalls that end after `after` (s): duration, start, whose."""
        t = self._t
        return ', '.join(f"{(t[b] - t[a]) * 1e3:.0f} ms at t={t[a]:.3f} s "
                         f"({'host, witnessed' if seen else 'no witness saw it'})"
                         for a, b, seen in self.stalls if t[b] > after) or 'none'

    def check(self, within, what, max_stalls=MAX_HOST_STALLS, max_share=MAX_LEFT_OUT_SHARE):
        """
        Assert that at most `max_stalls` host stalls left out at most `max_share` of `within`.

        Parameters
        ----------
        within : numpy.ndarray of bool
            The steps the test judges (before stalls are left out).
        what : str
            The run, for the message.
        max_stalls : int
            Host stalls that may be left out.
        max_share : float
            Share (0..1) of the steps `within` that may be left out.

        """
        after = self._t[within][0] if within.any() else np.inf
        count = self.host_stalls(after)
        left_out, total = self.left_out(within), float(np.sum(within)) * self._dt
        assert total > 0 and count <= max_stalls and left_out <= max_share * total, (
            f'{what}: {count} host stalls (at most {max_stalls}) left {left_out:.3f} s of '
            f'{total:.3f} s out (at most {max_share:.0%}): {self.describe(after)}')


class Witnesses(StallWitnesses):
    """
    :class:`stall_probe.StallWitnesses` for a test: stopped once, every report required.

    As a context manager it stops the witnesses on exit and, unless an exception is
    on its way, checks that each reported (:meth:`check_reported`).
    """

    def __init__(self):
        super().__init__(node_env())
        self._stopped = False

    def stop(self):
        """Stop every witness and collect its gaps (once; later calls do nothing)."""
        if not self._stopped:
            self._stopped = True
            super().stop()

    def check_reported(self):
        """Assert that every witness (one per CPU) reported its gaps."""
        assert self._stopped and len(self.gaps) == len(self.procs), \
            f'{len(self.gaps)} of {len(self.procs)} stall witnesses reported'

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        if exc[0] is None:
            self.check_reported()
        return False


def plant_step_ns(bag_dir, t):
    """
    Return when the plant published each step of `t` (s), in CLOCK_MONOTONIC ns.

    A plant state's publish time in the bag is the writer's wall clock (the
    middleware's source stamp); this process's offset of the wall clock from the
    monotonic one (constant but for a clock step) maps it to the witnesses' clock.
    """
    from dob_servo.bag.reader import BagReader
    from dob_servo.wire.cdr import decode_float64_multi_array
    offset = time.time_ns() - time.monotonic_ns()
    with BagReader(str(bag_dir)) as bag:
        published = {decode_float64_multi_array(data)[1][PLANT['t']]: publish_ns
                     for _, _, data, publish_ns in bag.messages([PLANT_STATE])}
    return np.array([published[step] for step in t], dtype=float) - offset


@functools.lru_cache(maxsize=None)
def best_case_amplitude(experiment='sine_disturbance'):
    """
    Return the applied-input DOB's best case (rad): its steady |y| amplitude at zero delay.

    Offline (``core.simulate.steady_sine_amplitude``: the paper's pid_dob with
    ``dob.input: applied``, no command delay, sine fit after 4 s of the 8-s run;
    0.005027 rad for the sine disturbance, ``bench/results/delay.json``). A real
    loop's commands are at least one period old, which only raises it.
    """
    from dob_servo.core.simulate import steady_sine_amplitude
    with tempfile.TemporaryDirectory() as workdir:
        overrides = Path(workdir) / 'applied.yaml'
        overrides.write_text(yaml.safe_dump({
            '/controller': {'ros__parameters': {'dob.input': 'applied'}},
            '/plant': {'ros__parameters': {'command_delay': 0}}}), encoding='utf-8')
        applied = experiment_from_files([*experiment_files(experiment, 'pid_dob'), overrides])
    return steady_sine_amplitude(applied, applied.disturbance['frequency_hz'], t_min=4.0)


def check_amplitude(worst, low, high, what):
    """Assert that the largest |y| judged, `worst` (rad), is in [`low`, `high`)."""
    assert low <= worst < high, (
        f'{what}: |y| reached {worst:.5f} rad, outside [{low:.5f}, {high}): above, the DOB did '
        f'not hold the disturbance; below, better than the offline best case '
        f'{best_case_amplitude():.6f} rad less {BEST_CASE_MARGIN:.0%}: a broken measurement')


def check_disturbance(t, d, experiment, what):
    """
    Assert that the disturbance reached the plant: the plant's applied `d` fits the commanded sine.

    Parameters
    ----------
    t, d : numpy.ndarray
        The plant's step times (s) and the disturbance it applied (V).
    experiment : ExperimentConfig
        The run's settings (the disturbance node's ``amplitude`` and ``frequency_hz``).
    what : str
        The run, for the message.

    """
    from dob_servo.core.metrics import fit_sine
    commanded = experiment.disturbance['amplitude']
    fitted = fit_sine(t, d, experiment.disturbance['frequency_hz']).amplitude
    assert abs(fitted - commanded) <= DISTURBANCE_TOLERANCE * commanded, (
        f'{what}: the disturbance the plant applied fits {fitted:.4f} V, not the commanded '
        f'{commanded} V (+-{DISTURBANCE_TOLERANCE:.0%}): it did not reach the plant')


def summary_faults(output, node):
    """Return the faults dict of a node's closing summary line."""
    found = re.findall(rf'\[{node}\].*faults (\{{[^}}]*\}})', output)
    assert found, f'no closing summary with faults from {node}:\n{output}'
    return ast.literal_eval(found[-1])


def run_executable(exe, args, timeout=30.0, **env):
    """Run an executable to completion in its own session; return (code, stdout, stderr)."""
    proc = subprocess.Popen([str(exe), *args], env=node_env(**env), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f'{exe} did not exit within {timeout} s:\n{out}\n{err}') from None
    return proc.returncode, out, err
