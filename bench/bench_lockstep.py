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
Lockstep speed: steps per second of the full loop against a bare rclpy round trip.

The loop is the four real executables (plant, controller, reference,
disturbance; no recorder) on ``sine_disturbance/pid_dob``, started as
``scripts/run_experiment.sh`` starts them without a recorder (the two sources
at nice 19), with the speed settings of ``config/paper.yaml``: ``/clock`` every
``clock_every`` steps, sources ``lookahead_steps`` ahead, and the plant holding
``cpu_latency_us`` (Linux PM QoS); ``--baseline`` turns all three off. The plant's
``stats_file`` gives the steps and the wall time from the start of stepping
to the last step. In the same run, before and after the loop, ``bench/ping.py``
and ``bench/pong.py`` measure a bare two-process rclpy round trip with the same
message type and QoS, on rclpy's stock ``SingleThreadedExecutor``, while this
process holds the same CPU latency request as the plant: once before each repeat
and once at the end. Ratio = the median over the repeats of the loop's step time
over the mean of the round trips measured just before and after it (the machine
is shared and drifts; target <= 1.5); the median step over the mean of all round
trips is reported as well. Each repeat also runs the
plant and the controller alone (no sources: the floor of the loop). The nodes run on
``dob_servo.runtime.executor.LeanExecutor`` (``run_node``'s default); with
``--compare-stock`` each repeat also runs the loop on the stock executor
(``DOB_SERVO_EXECUTOR=SingleThreadedExecutor``), interleaved, so both are
measured under the same load. Each repeat also runs the composed loop
(``servo``: the four nodes in one process, the control path by direct calls;
``composed`` in the JSON, target >= 2x the steps/s of the separate processes,
per repeat against the separate loop run just before it). Results go to
``bench/results/lockstep.json``.

Run: ``python bench/bench_lockstep.py [--duration 8] [--repeats 3] [--compare-stock]
[--baseline --output bench/results/lockstep_baseline.json]`` (inside the .venv).
"""

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time

from dob_servo.runtime.realtime import REALTIME_CONTROLLER_PRIORITY

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
BIN = os.path.join(os.environ.get('DOB_SERVO_VENV', os.path.join(REPO, '.venv')), 'bin')
RESULTS = os.path.join(HERE, 'results')
TARGET_RATIO = 1.5
#: The composed loop's steps/s over the separate processes' (issue 11, requirement 3).
TARGET_COMPOSED_SPEEDUP = 2.0
#: As scripts/run_experiment.sh starts them without a recorder: the sources at nice 19.
SOURCE_NICE = {'reference': ('nice', '-n', '19'), 'disturbance': ('nice', '-n', '19')}


def bench_env(domain):
    """Return the environment of the benchmark's processes (private domain, localhost)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    if env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') == 'rmw_fastrtps_cpp':
        # As scripts/run_experiment.sh: quicker initial discovery, unless a profile is set.
        env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE',
                       os.path.join(REPO, 'config', 'fastdds.xml'))
    return env


def start(args, env, log):
    """Start a process in its own session (stopped later by its group id)."""
    return subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def stop(procs, timeout=15.0):
    """SIGINT each process group, wait, SIGKILL what is left; return the exit codes."""
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
    codes = []
    for proc in procs:
        try:
            codes.append(proc.wait(timeout=timeout))
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            codes.append(proc.wait())
    return codes


def params_args(experiment='sine_disturbance', variant='pid_dob'):
    """Return the --params-file arguments of a paper experiment."""
    from dob_servo.core.config import experiment_files
    args = []
    for path in experiment_files(experiment, variant):
        args += ['--params-file', str(path)]
    return args


LOOP = ('controller', 'reference', 'disturbance')
#: ``--baseline``: the loop without its speed settings of config/paper.yaml (/clock on
#: every step, sources one step ahead, no CPU latency request); (plant, sources).
BASELINE = (('clock_every:=1', 'cpu_latency_us:=-1'), ('lookahead_steps:=1',))


def shipped_settings():
    """Return the speed settings of config/paper.yaml (plant and sources)."""
    from dob_servo.core.config import load_params_file
    paper = load_params_file(os.path.join(REPO, 'config', 'paper.yaml'))
    return {'clock_every': paper['plant'].get('clock_every', 1),
            'cpu_latency_us': paper['plant'].get('cpu_latency_us', -1),
            'lookahead_steps': paper['disturbance'].get('lookahead_steps', 1)}


#: The plant and the controller alone: the floor of the loop, without the sources.
PAIR = ('controller',)


def run_loop(plant_params, env, workdir, timeout, peers=True, names=LOOP, source_params=(),
             composed=False):
    """
    Run the plant and its peers until the plant exits; return (exit code, stats, log text).

    Parameters
    ----------
    plant_params : list of str
        ``name:=value`` settings for the plant (after the params files).
    env : dict
        Environment of the node processes.
    workdir : str
        Directory for the log and the plant's stats file.
    timeout : float
        Longest wait for the plant (s).
    peers : bool
        False: the plant alone (realtime only; it then waits for no subscriber).
    names : tuple of str
        The peers: :data:`LOOP` (default) or :data:`PAIR` (then the controller
        waits for no reference and the plant for no disturbance).
    source_params : sequence of str
        ``name:=value`` settings for the reference and the disturbance.
    composed : bool
        Run the loop of `names` as one ``servo`` process (`source_params`
        then apply to every node that declares them).

    """
    stats_path = os.path.join(workdir, f'stats_{time.monotonic_ns()}.json')
    log_path = os.path.join(workdir, 'loop.log')
    files = params_args()
    with open(log_path, 'a', encoding='utf-8') as log:
        names = names if peers else ()
        alone = [] if 'reference' in names else ['-p', 'wait_for_reference:=false']
        realtime = 'mode:=realtime' in plant_params
        if realtime:
            # As scripts/run_experiment.sh: the controller in realtime too (a lockstep one
            # falls behind a realtime plant, and now stops with exit 2), applied-input DOB.
            alone += ['-p', 'mode:=realtime', '-p', 'dob.input:=applied',
                      '-p', f'realtime_priority:={REALTIME_CONTROLLER_PRIORITY}']
        sources = [a for param in source_params for a in ('-p', param)]
        peers = [] if composed else [
            start([*SOURCE_NICE.get(name, ()), os.path.join(BIN, name), '--ros-args',
                   *files, *(alone if name == 'controller' else sources)], env, log)
            for name in names]
        executable = 'servo' if composed else 'plant'
        plant_args = [os.path.join(BIN, executable), '--ros-args', *files,
                      *(sources if composed else ()),
                      '-p', f'wait_for_subscribers:={min(len(names), 1)}',
                      '-p', f'wait_for_clock_subscribers:={len(names)}',
                      '-p', f'stats_file:={stats_path}']
        if names == PAIR:
            plant_args += ['-p', 'wait_for_disturbance:=false']
        for param in plant_params:
            plant_args += ['-p', param]
        if composed and realtime:
            plant_args += ['-p', 'dob.input:=applied']  # -p joins /**: the composed controller
        plant = start(plant_args, env, log)
        try:
            code = plant.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            code = None
        stop([plant] + peers)
    stats = {}
    if os.path.exists(stats_path):
        with open(stats_path, encoding='utf-8') as handle:
            stats = json.load(handle)
    with open(log_path, encoding='utf-8') as handle:
        text = handle.read()
    return code, stats, text


def ping_pong(env, workdir, count, warmup=200, cpu_latency_us=-1):
    """
    Measure a bare rclpy round trip between two processes; return ping's JSON.

    While it runs, this process holds the CPU latency request `cpu_latency_us`
    (as the plant does during the loop), so both run under the same power management.
    """
    from dob_servo.runtime.cpu_latency import CpuLatencyRequest
    with open(os.path.join(workdir, 'pingpong.log'), 'a', encoding='utf-8') as log, \
            CpuLatencyRequest(cpu_latency_us) as request:
        pong = start([sys.executable, os.path.join(HERE, 'pong.py')], env, log)
        try:
            out = subprocess.run([sys.executable, os.path.join(HERE, 'ping.py'), str(count),
                                  str(warmup)], env=env, capture_output=True, text=True,
                                 timeout=300, start_new_session=True)
        finally:
            stop([pong])
    if out.returncode != 0:
        raise SystemExit(f'bench_lockstep: ping failed ({out.returncode}): {out.stderr}')
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result['cpu_latency'] = request.status
    return result


def loop_run(opts, env, workdir, names=LOOP, composed=False):
    """Run the loop once; return its entry (steps, wall time, steps/s, ms/step, faults)."""
    plant, sources = BASELINE if opts.baseline else ((), ())
    code, stats, log = run_loop([f'duration:={opts.duration}', *plant], env, workdir,
                                timeout=60.0 + 30.0 * opts.duration, names=names,
                                source_params=sources, composed=composed)
    if code != 0 or not stats.get('wall_s'):
        raise SystemExit(f'bench_lockstep: plant exited with {code}:\n{log[-3000:]}')
    step_s = stats['wall_s'] / stats['steps']
    return {'steps': stats['steps'], 'wall_s': stats['wall_s'], 'steps_per_s': 1.0 / step_s,
            'step_ms': step_s * 1e3, 'faults': stats.get('faults'),
            'clock_every': stats.get('clock_every'), 'cpu_latency': stats.get('cpu_latency')}


def median_step(runs):
    """Return the median step time (s) of loop runs."""
    return sorted(run['step_ms'] for run in runs)[len(runs) // 2] / 1e3


def write_result(path, result):
    """Add the machine, the date and the provenance to `result`; write it as JSON to `path`."""
    from provenance import provenance
    result['machine'] = {
        'cpus': os.cpu_count(), 'python': platform.python_version(),
        'platform': platform.platform(),
        'rmw': os.environ.get('RMW_IMPLEMENTATION', 'default (rmw_fastrtps_cpp)'),
        'executor': os.environ.get('DOB_SERVO_EXECUTOR', 'LeanExecutor')}
    result['date'] = time.strftime('%Y-%m-%d')
    result['provenance'] = provenance()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as handle:
        json.dump(result, handle, indent=2)
        handle.write('\n')


def main():
    """Run the benchmark and write bench/results/lockstep.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--duration', type=float, default=8.0,
                        help='simulated s per run (8: a paper experiment)')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--round-trips', type=int, default=3000)
    parser.add_argument('--output', default=os.path.join(RESULTS, 'lockstep.json'))
    parser.add_argument('--compare-stock', action='store_true',
                        help='also run each repeat on the stock SingleThreadedExecutor')
    parser.add_argument('--baseline', action='store_true',
                        help='without the speed settings of config/paper.yaml (clock_every 1, '
                             'lookahead_steps 1, cpu_latency_us -1)')
    parser.add_argument('--domain', type=int, default=None,
                        help='ROS_DOMAIN_ID of the run (default: 190 + pid % 40)')
    opts = parser.parse_args()
    env = bench_env(190 + os.getpid() % 40 if opts.domain is None else opts.domain)
    workdir = tempfile.mkdtemp(prefix='bench_lockstep_')
    stock_env = dict(env, DOB_SERVO_EXECUTOR='SingleThreadedExecutor')
    pings, loops, stock_loops, pairs, composed = [], [], [], [], []
    settings = shipped_settings()
    if opts.baseline:
        settings = {'clock_every': 1, 'cpu_latency_us': -1, 'lookahead_steps': 1}
    latency = settings['cpu_latency_us']
    for repeat in range(opts.repeats):
        pings.append(ping_pong(env, workdir, opts.round_trips, cpu_latency_us=latency))
        pairs.append(loop_run(opts, env, workdir, names=PAIR))
        print(f'pair {repeat + 1}/{opts.repeats} (plant + controller): '
              f"{pairs[-1]['steps_per_s']:.0f} steps/s ({pairs[-1]['step_ms']:.3f} ms/step)",
              flush=True)
        runs = [(env, loops, 'lean')]
        if opts.compare_stock:
            runs.append((stock_env, stock_loops, 'stock'))
        for run_env, runs_list, label in runs:
            entry = loop_run(opts, run_env, workdir)
            runs_list.append(entry)
            print(f'loop {repeat + 1}/{opts.repeats} ({label} executor): '
                  f"{entry['steps_per_s']:.0f} steps/s ({entry['step_ms']:.3f} ms/step)",
                  flush=True)
        composed.append(loop_run(opts, env, workdir, composed=True))
        composed[-1]['speedup_over_separate'] = \
            composed[-1]['steps_per_s'] / loops[-1]['steps_per_s']
        print(f'composed {repeat + 1}/{opts.repeats} (servo): '
              f"{composed[-1]['steps_per_s']:.0f} steps/s "
              f"({composed[-1]['speedup_over_separate']:.2f}x the separate loop)", flush=True)
    pings.append(ping_pong(env, workdir, opts.round_trips, cpu_latency_us=latency))
    rtt = sum(p['mean_s'] for p in pings) / len(pings)
    step = median_step(loops)
    # Each repeat against the round trips measured just before and just after it.
    per_repeat = sorted(
        loop['step_ms'] / 1e3 / ((pings[i]['mean_s'] + pings[i + 1]['mean_s']) / 2)
        for i, loop in enumerate(loops))
    ratio = per_repeat[len(per_repeat) // 2]
    result = {
        'benchmark': 'lockstep loop (plant+controller+reference+disturbance, no recorder) '
                     'vs bare rclpy ping-pong, same run',
        'experiment': 'sine_disturbance/pid_dob',
        'source_niceness': 19,
        'settings': settings,
        'baseline': opts.baseline,
        'duration_s': opts.duration,
        'loop_runs': loops,
        'median_steps_per_s': 1.0 / step,
        'median_step_ms': step * 1e3,
        'ping_pong': pings,
        'round_trip_mean_ms': rtt * 1e3,
        'ratio_per_repeat': per_repeat,
        'ratio_step_over_round_trip': ratio,
        'ratio_median_step_over_mean_round_trip': step / rtt,
        'target_ratio': TARGET_RATIO,
        'meets_target': ratio <= TARGET_RATIO,
        'plant_controller_only': {
            'loop_runs': pairs, 'median_steps_per_s': 1.0 / median_step(pairs),
            'median_step_ms': median_step(pairs) * 1e3,
            'ratio_step_over_round_trip': median_step(pairs) / rtt},
    }
    speedups = sorted(run['speedup_over_separate'] for run in composed)
    speedup = speedups[len(speedups) // 2]
    result['composed'] = {
        'loop_runs': composed, 'median_steps_per_s': 1.0 / median_step(composed),
        'median_step_ms': median_step(composed) * 1e3,
        'ratio_step_over_round_trip': median_step(composed) / rtt,
        'speedup_per_repeat': speedups, 'median_speedup_over_separate': speedup,
        'target_speedup': TARGET_COMPOSED_SPEEDUP,
        'meets_target': speedup >= TARGET_COMPOSED_SPEEDUP}
    if stock_loops:
        stock = median_step(stock_loops)
        result['stock_executor'] = {
            'loop_runs': stock_loops, 'median_steps_per_s': 1.0 / stock,
            'median_step_ms': stock * 1e3, 'ratio_step_over_round_trip': stock / rtt,
            'speedup_of_lean': stock / step}
        print(f'stock executor: {1.0 / stock:.0f} steps/s, ratio {stock / rtt:.2f}; '
              f'lean is {stock / step:.2f}x faster', flush=True)
    write_result(opts.output, result)
    print(f'bench_lockstep: {1.0 / step:.0f} steps/s, step {step * 1e3:.3f} ms, round trip '
          f'{rtt * 1e3:.3f} ms, ratio {ratio:.2f} (target <= {TARGET_RATIO}); plant + '
          f'controller alone ratio {median_step(pairs) / rtt:.2f}; composed '
          f'{1.0 / median_step(composed):.0f} steps/s, {speedup:.2f}x the separate loop '
          f'(target >= {TARGET_COMPOSED_SPEEDUP}) -> {opts.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
