#!/usr/bin/env python3
"""The soak test: N engine processes under `opros run`, one random engine SIGKILLed every K s.

    scripts/soak.sh [--minutes M] [--nodes N] [--kill-every K] [--seed S] [--out FILE] [--keep]

It writes an application profile of N nodes (default 20) into a temporary directory: one
`SoakNode` component per node (components/src/soak.rs), periodic at 1 kHz (SCHED_FIFO), in a
ring — node i sends to node i+1 FIFO data every cycle, an event every 10 cycles and a
non-blocking `SoakEcho.echo` call every 10 cycles. Every node restarts on failure without backoff.
Once every node runs, it kills one node chosen at random (seeded, the seed is printed) with
SIGKILL every K s (default 30), finding its engine among the supervisor's children by the
`--node` argument the supervisor gives it, and waits until the supervisor reports it started
again. After M minutes (default 10) it stops the run with SIGINT and reports, on stdout and as
JSON (`--out`, default target/soak-report.json; the temporary directory is removed unless
`--keep` or the run was incomplete):

- per kill: the restart time, from the supervisor's detection of the death ("crashed") to the
  engine's "started" (every component Active again), in the supervisor's own clock; and the
  time from the kill to the supervisor's line "started" as this script read it (goal ≤ 100 ms);
- samples lost on the FIFO connections, counted by the readers from the sequence numbers in
  the samples (a gap within one writer incarnation; a restarted writer is a new incarnation and
  its numbering starts again, so only pairs that both lived are counted; goal 0), events lost
  the same way, and the samples a restarted writer sent before its reader was connected again;
- deadline misses and overruns of every component, and the host stalls of the executors in
  the survivors' engine reports (goal 0 misses outside host stalls);
- what the killed node's peers saw while it was gone: the platform has no stale flag on an
  input whose writer died, so the report gives what a reader can observe — the cycles without
  new data and the age of its last value when data came again (from the reader's outage
  records), and the calls the caller's `SoakEcho` saw fail.

The exit status is 1 when the run is incomplete: the nodes did not all come up, a kill was not
followed by a restart of that node, a node wrote no stats, a reader never received data, or the
run did not stop cleanly. The timing goals are reported, not asserted.
"""
import argparse
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
PERIOD_MS = 1
# Room for a host stall of this many periods before the reader's queue overflows.
FIFO = 500
EVENT_EVERY = 10   # components/src/soak.rs: an event every 10 cycles
UP_TIMEOUT_S = 300        # generous: a busy machine may take long to start 20 engines
RESTART_TIMEOUT_S = 600   # a killed node not started again within this is a failure
STOP_TIMEOUT_S = 120


def component_profile(stats_dir):
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<component_profile>
	<name>SoakNode</name>
	<description>Soak ring node: FIFO data, events and SoakEcho calls to the next node</description>
	<execution_semantics>
		<type>periodic</type>
		<period>{PERIOD_MS}</period>
		<priority>20</priority>
		<policy>SCHED_FIFO</policy>
	</execution_semantics>
	<properties>
		<property name="stats_dir" type="std::string">{stats_dir}</property>
	</properties>
	<data_type_list>
		<reference>SoakTypes.xml</reference>
	</data_type_list>
	<ports>
		<data_port>
			<name>DataOut</name>
			<data_type>SoakSample</data_type>
			<usage>output</usage>
		</data_port>
		<data_port>
			<name>DataIn</name>
			<data_type>SoakSample</data_type>
			<usage>input</usage>
			<policy>FIFO</policy>
			<policy_param name="size">{FIFO}</policy_param>
		</data_port>
		<event_port>
			<name>EventOut</name>
			<data_type>SoakSample</data_type>
			<usage>output</usage>
		</event_port>
		<event_port>
			<name>EventIn</name>
			<data_type>SoakSample</data_type>
			<usage>input</usage>
			<policy>FIFO</policy>
			<policy_param name="size">{FIFO // EVENT_EVERY}</policy_param>
		</event_port>
		<service_port>
			<name>EchoOut</name>
			<type>SoakEcho</type>
			<usage>required</usage>
			<reference>SoakEcho.xml</reference>
		</service_port>
		<service_port>
			<name>EchoIn</name>
			<type>SoakEcho</type>
			<usage>provided</usage>
			<reference>SoakEcho.xml</reference>
		</service_port>
	</ports>
</component_profile>
"""


TYPES = """<?xml version="1.0" encoding="UTF-8"?>
<data_type>
	<struct name="SoakSample">
		<item type="unsigned long">incarnation</item>
		<item type="unsigned long">seq</item>
		<item type="unsigned long">sent_ns</item>
	</struct>
</data_type>
"""

ECHO = """<?xml version="1.0" encoding="UTF-8"?>
<service_port_type_profile>
	<service_port_type>
		<type_name>SoakEcho</type_name>
		<method name="echo" return_type="unsigned long long" call_type="nonblocking">
			<param index="1">
				<type>unsigned long long</type>
				<name>value</name>
			</param>
		</method>
	</service_port_type>
</service_port_type_profile>
"""


def name(i):
    return f"soak{i:02d}"


def node(i):
    return f"n{i:02d}"


def application(n):
    nodes = ''.join(f'\t\t<node id="{node(i)}" restart="on-failure" max_restarts="1000" '
                    f'backoff_ms="0"/>\n' for i in range(n))
    subs = ''.join(f'\t\t<subcomponent>\n\t\t\t<node_id>{node(i)}</node_id>\n'
                   f'\t\t\t<name>{name(i)}</name>\n\t\t\t<reference>SoakNode.xml</reference>\n'
                   f'\t\t</subcomponent>\n' for i in range(n))
    conns = ''
    for i in range(n):
        j = (i + 1) % n
        for kind, out, inp in (('data', 'DataOut', 'DataIn'), ('event', 'EventOut', 'EventIn'),
                               ('service', 'EchoOut', 'EchoIn')):
            conns += (f'\t\t<port_connection port_type="{kind}">\n'
                      f'\t\t\t<source component_name="{name(i)}" port_name="{out}"/>\n'
                      f'\t\t\t<target component_name="{name(j)}" port_name="{inp}"/>\n'
                      f'\t\t</port_connection>\n')
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<application_profile>\n'
            f'\t<name>soak</name>\n\t<description>Soak: {n} engines in a ring</description>\n'
            f'\t<nodes>\n{nodes}\t</nodes>\n\t<subcomponents>\n{subs}\t</subcomponents>\n'
            f'\t<port_connections>\n{conns}\t</port_connections>\n</application_profile>\n')


class Supervisor:
    """`opros run` with its stderr read line by line, each line stamped on arrival."""

    LINE = re.compile(r'node (\S+): (\w+) (.*)$')

    def __init__(self, exe, profile, report, log_path):
        self.proc = subprocess.Popen([exe, 'run', profile, '--report', report],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     text=True, bufsize=1)
        self.log = open(log_path, 'w')
        self.cond = threading.Condition()
        self.up = False
        self.events = []       # (monotonic_ns, node, event, detail)
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        for line in self.proc.stderr:
            t = time.monotonic_ns()
            self.log.write(line)
            with self.cond:
                if re.search(r'all \d+ nodes running', line):
                    self.up = True
                m = self.LINE.search(line)
                if m:
                    self.events.append((t, m.group(1), m.group(2), m.group(3)))
                self.cond.notify_all()
        self.log.flush()
        with self.cond:
            self.cond.notify_all()

    def wait(self, pred, timeout):
        deadline = time.monotonic() + timeout
        with self.cond:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self.thread.is_alive()):
                    return pred()
                self.cond.wait(min(left, 0.5))
            return True

    def engine_pid(self, node_id):
        """The pid of the engine of `node_id`: a child of the supervisor with `--node node_id`."""
        try:
            kids = open(f'/proc/{self.proc.pid}/task/{self.proc.pid}/children').read().split()
        except OSError:
            return None
        for k in kids:
            try:
                args = open(f'/proc/{k}/cmdline', 'rb').read().split(b'\0')
            except OSError:
                continue
            if b'engine' in args and b'--node' in args:
                i = args.index(b'--node')
                if i + 1 < len(args) and args[i + 1].decode() == node_id:
                    return int(k)
        return None


def read_stats(stats_dir):
    out = []
    for f in sorted(os.listdir(stats_dir)):
        if f.endswith('.json'):
            with open(os.path.join(stats_dir, f)) as fh:
                out.append(json.load(fh))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--nodes', type=int, default=20)
    ap.add_argument('--kill-every', type=float, default=30.0)
    ap.add_argument('--seed', type=int, default=None)
    ap.add_argument('--out', default=os.path.join(ROOT, 'target', 'soak-report.json'))
    ap.add_argument('--keep', action='store_true',
                    help='keep the profiles, logs and stats files (kept anyway when incomplete)')
    ap.add_argument('--opros', default=None, help='the opros binary (default: cargo build -p opros)')
    a = ap.parse_args()
    seed = a.seed if a.seed is not None else int.from_bytes(os.urandom(4), 'little')
    rng = random.Random(seed)

    exe = a.opros
    if exe is None:
        subprocess.run(['cargo', 'build', '-p', 'opros', '--locked', '--quiet'], cwd=ROOT,
                       check=True)
        exe = os.path.join(os.environ.get('CARGO_TARGET_DIR', os.path.join(ROOT, 'target')),
                           'debug', 'opros')
    work = tempfile.mkdtemp(prefix='opros-soak-')
    stats_dir = os.path.join(work, 'stats')
    os.makedirs(stats_dir)
    for f, text in (('SoakNode.xml', component_profile(stats_dir)), ('SoakTypes.xml', TYPES),
                    ('SoakEcho.xml', ECHO), ('soak.xml', application(a.nodes))):
        with open(os.path.join(work, f), 'w') as fh:
            fh.write(text)
    out = a.out
    run_report = os.path.join(work, 'run-report.json')
    print(f'soak: {a.nodes} engines, {a.minutes} min, a SIGKILL every {a.kill_every} s, '
          f'seed {seed}, files in {work}', flush=True)

    sup = Supervisor(exe, os.path.join(work, 'soak.xml'), run_report,
                     os.path.join(work, 'supervisor.log'))
    problems = []
    kills = []
    if not sup.wait(lambda: sup.up, UP_TIMEOUT_S):
        problems.append('the nodes did not all come up (see supervisor.log)')
    else:
        t_up = time.monotonic()
        end = t_up + a.minutes * 60
        next_kill = t_up + a.kill_every
        while next_kill < end and sup.proc.poll() is None:
            time.sleep(max(0.0, next_kill - time.monotonic()))
            next_kill += a.kill_every
            i = rng.randrange(a.nodes)
            pid = sup.engine_pid(node(i))
            if pid is None:
                problems.append(f'no engine found for node {node(i)}')
                continue
            with sup.cond:
                seen = len(sup.events)
            t_kill = time.monotonic_ns()
            os.kill(pid, signal.SIGKILL)
            k = {'node': node(i), 'component': name(i), 'pid': pid, 'kill_ns': t_kill}

            def started():
                return any(n == node(i) and e == 'started'
                           for (_, n, e, _) in sup.events[seen:])
            if sup.wait(started, RESTART_TIMEOUT_S):
                t_started = next(t for (t, n, e, _) in sup.events[seen:]
                                 if n == node(i) and e == 'started')
                k['kill_to_started_line_ms'] = (t_started - t_kill) / 1e6
            else:
                problems.append(f'node {node(i)} (pid {pid}) was not started again within '
                                f'{RESTART_TIMEOUT_S} s of its kill')
            kills.append(k)
            print(f'soak: killed {node(i)} pid {pid}; '
                  f'started again after {k.get("kill_to_started_line_ms", float("nan")):.1f} ms '
                  f'(kill to the supervisor\'s line)', flush=True)
        time.sleep(max(0.0, end - time.monotonic()))
    if sup.proc.poll() is None:
        sup.proc.send_signal(signal.SIGINT)
    try:
        code = sup.proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        sup.proc.kill()
        code = sup.proc.wait()
        problems.append(f'the supervisor did not stop within {STOP_TIMEOUT_S} s of SIGINT')
    sup.thread.join(10)
    if code != 0:
        problems.append(f'opros run exited with status {code} (see supervisor.log)')

    report = analyse(a, seed, work, stats_dir, run_report, kills, problems)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, 'w') as fh:
        json.dump(report, fh, indent=1)
    print_summary(report, out)
    if report['problems'] or a.keep:
        print(f'soak: profiles, supervisor.log and stats kept in {work}')
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if report['problems'] else 0


def analyse(a, seed, work, stats_dir, run_report, kills, problems):
    stats = read_stats(stats_dir)
    by_comp = {}
    for s in stats:
        by_comp.setdefault(s['instance'], []).append(s)
    try:
        rr = json.load(open(run_report))
    except (OSError, ValueError) as e:
        rr = None
        problems.append(f'no run report: {e}')
    # Restart times in the supervisor's clock: "crashed" → next "started" of the node.
    sup_events = rr['supervision'] if rr else []
    for k in kills:
        crashed = [e for e in sup_events if e['node'] == k['node'] and e['event'] == 'crashed'
                   and f"pid {k['pid']} " in e['detail'] + ' ']
        if crashed:
            c = crashed[0]['at_s']
            later = [e['at_s'] for e in sup_events if e['node'] == k['node']
                     and e['event'] == 'started' and e['at_s'] >= c]
            if later:
                k['restart_ms'] = (min(later) - c) * 1e3
                if 'kill_to_started_line_ms' in k:
                    # How long the supervisor took to see the death (plus the log pipe's delay).
                    k['kill_to_crash_seen_ms'] = k['kill_to_started_line_ms'] - k['restart_ms']
            else:
                problems.append(f"the report shows no start of {k['node']} after its kill")
        else:
            problems.append(f"the report shows no crash of {k['node']} pid {k['pid']}")
    for i in range(a.nodes):
        if name(i) not in by_comp:
            problems.append(f'{name(i)} wrote no stats')
    total = lambda key: sum(s[key] for s in stats)
    for i in range(a.nodes):
        final = [s for s in by_comp.get(name(i), [])]
        if final and max(s['data_received'] for s in final) == 0:
            problems.append(f'{name(i)} never received data from {name((i - 1) % a.nodes)}')
    # What the readers and callers of each killed node saw.
    n = a.nodes
    for k in kills:
        i = int(k['component'][4:])
        reader, caller = name((i + 1) % n), name((i - 1) % n)
        lo = k['kill_ns'] - 200_000_000
        hi = k['kill_ns'] + int(a.kill_every * 1e9)
        seen = [o for s in by_comp.get(reader, []) for o in s['outage_list']
                if lo <= o['start_ns'] <= hi]
        k['reader'] = reader
        k['caller'] = caller
        if seen:
            o = min(seen, key=lambda o: abs(o['start_ns'] - k['kill_ns']))
            k['reader_cycles_without_data'] = o['cycles']
            k['reader_last_value_age_at_resume_ms'] = o['age_at_resume_us'] / 1e3
        else:
            k['reader_cycles_without_data'] = None   # the reader itself was killed, or no gap
    host_stalls = 0
    host_stall_max_us = 0.0
    for nr in (rr['nodes'] if rr else []):
        for e in ((nr.get('report') or {}).get('executors') or []):
            host_stalls += e.get('host_stalls', 0)
            host_stall_max_us = max(host_stall_max_us, e.get('host_stall_max_us', 0.0))
    restart = sorted(k['restart_ms'] for k in kills if 'restart_ms' in k)
    return {
        'nodes': a.nodes, 'minutes': a.minutes, 'kill_every_s': a.kill_every, 'seed': seed,
        'period_ms': PERIOD_MS, 'files': work,
        'kills': kills,
        'restart_ms': summary(restart),
        'restart_goal_ms': 100,
        'restarts_over_goal': sum(1 for r in restart if r > 100),
        'data_received': total('data_received'),
        'data_lost_between_live_pairs': total('data_lost'),
        'data_lost_by_reader': {c: sum(s['data_lost'] for s in ss) for c, ss in by_comp.items()
                                if any(s['data_lost'] for s in ss)},
        'fifo_size': FIFO,
        'data_out_of_order': total('data_out_of_order'),
        'data_before_reconnect_after_writer_restart': total('restart_first_seq'),
        'writer_restarts_seen': total('writer_restarts'),
        'events_received': total('events_received'),
        'events_lost_between_live_pairs': total('events_lost'),
        'calls_answered': total('calls_answered'),
        'calls_failed': total('calls_failed'),
        'calls_wrong': total('calls_wrong'),
        'cycles': total('cycles'),
        'deadline_misses': total('deadline_misses'),
        'overruns': total('overruns'),
        'over_budget': total('over_budget'),
        'late_starts': total('late_starts'),
        'host_stalls_in_final_engine_reports': host_stalls,
        'host_stall_max_us': host_stall_max_us,
        'stale_flag': 'none: the platform has no stale flag for an input whose writer died; '
                      'the per-kill reader figures are what a reader observes',
        'incarnations': len(stats),
        'problems': problems,
    }


def summary(xs):
    if not xs:
        return None
    q = lambda p: xs[min(len(xs) - 1, int(p * (len(xs) - 1) + 0.5))]
    return {'n': len(xs), 'min': xs[0], 'p50': q(0.5), 'p90': q(0.9), 'max': xs[-1]}


def print_summary(r, out):
    print('soak: per kill (restart = supervisor "crashed" → "started"):')
    for k in r['kills']:
        print(f"  {k['node']} pid {k['pid']}: restart {k.get('restart_ms', float('nan')):.1f} ms, "
              f"kill→started line {k.get('kill_to_started_line_ms', float('nan')):.1f} ms; "
              f"reader {k['reader']}: {k['reader_cycles_without_data']} cycles without data, "
              f"last value {k.get('reader_last_value_age_at_resume_ms', float('nan')):.1f} ms old "
              f"when data came again")
    print(f"soak: restart ms {r['restart_ms']} ({r['restarts_over_goal']} over the "
          f"{r['restart_goal_ms']} ms goal)")
    for key in ('data_received', 'data_lost_between_live_pairs', 'data_out_of_order',
                'data_before_reconnect_after_writer_restart', 'writer_restarts_seen',
                'events_received', 'events_lost_between_live_pairs', 'calls_answered',
                'calls_failed', 'calls_wrong', 'cycles', 'deadline_misses', 'overruns',
                'over_budget', 'late_starts', 'host_stalls_in_final_engine_reports',
                'host_stall_max_us', 'incarnations'):
        print(f'soak: {key} = {r[key]}')
    print(f"soak: stale flag: {r['stale_flag']}")
    print(f'soak: report written to {out}')
    for p in r['problems']:
        print(f'soak: PROBLEM: {p}', file=sys.stderr)
    print('soak: ' + ('INCOMPLETE' if r['problems'] else 'complete: every kill was followed by a '
                      'restart'))


if __name__ == '__main__':
    sys.exit(main())
