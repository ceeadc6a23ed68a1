"""The reliability table: inputs tried, faults injected, what happened, and the test that
shows it — as Markdown in ``out/faults/table.md``; ``--write`` also puts it in
``docs/reliability.md`` between ``<!-- faults:begin -->`` and ``<!-- faults:end -->``
(``test/test_faults_sim.py`` checks that the document quotes what this prints).

Rows come from three places, each run here, so the table says what *this* checkout does:

1. the headless fault cases of :mod:`aerial_manipulator.sim.faults` (run in this process:
   their measured outcome and their checks);
2. pytest over the ROS-graph fault tests (``test/test_faults_graph.py``), the bad-input
   matrix and parameter refusal (``test/test_nodes_bad_input.py``, ``test/test_nodes_cli.py``)
   and the security posture (``test/test_security_posture.py``): the outcome of each test
   (parametrised cases counted) from pytest's JUnit XML, beside what the test injects and
   asserts;
3. the soak's summary (``out/soak/soak.md`` from :mod:`aerial_manipulator.bench.soak`),
   referenced when present.

``--no-pytest`` leaves out part 2 (its rows then say "not run"); ``--junit FILE ...`` reuses
the JUnit XML of earlier pytest runs of those files (a later file's outcome of a test replaces
an earlier one's, so a rerun of some tests can be added).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / 'docs' / 'reliability.md'
BEGIN, END = '<!-- faults:begin -->', '<!-- faults:end -->'
PYTEST_FILES = ('test/test_faults_graph.py', 'test/test_nodes_bad_input.py',
                'test/test_nodes_cli.py', 'test/test_security_posture.py',
                'test/test_crazyflie_bridge.py')
_MATRIX = ('NaN/inf fields, non-unit and zero quaternions, wrong frame_id, JointState wrong '
           'names/lengths, stamps zero/backwards/duplicate/far future, huge values, bursts '
           'of 10× the nominal rate, on every subscribed topic')
_KEPT = ('keeps running; outputs finite and bounded; each message counted in /diagnostics '
         'under rejected.<topic>.<reason>; warning logged at most once (rate-limited)')
#: test id (file::function) → (inputs tried / fault injected, what happens)
PYTEST_ROWS = {
    'test_faults_graph.py::test_l1_killed_torque_times_out_to_zero_without_a_spike': (
        'l1_node SIGKILLed mid-flight (ROS graph, sim_node lockstep)',
        'L1 torque in the firmware exactly 0 within augmentation_timeout_s (0.1 s) + radio '
        'latency of its last message; one step ≤ its last value + 1 mN·m; vehicle on baseline'),
    'test_faults_graph.py::test_restarted_l1_node_rejoins_and_its_torque_resumes': (
        'a new l1_node started 0.5 s after the kill',
        'rejoins the graph: answers every tick again, the firmware applies its torque'),
    'test_faults_graph.py::test_accel_estimator_killed_feedforward_falls_back_and_keeps_'
    'answering': (
        'accel_estimator_node SIGKILLed',
        'feedforward_node falls back to θ̈ = 0 (event.accel_fallback) and answers every tick'),
    'test_faults_graph.py::test_feedforward_killed_torque_times_out_to_zero_without_a_spike': (
        'feedforward_node SIGKILLed mid-flight (mode full)',
        'feedforward torque in the firmware exactly 0 within the timeout of its last message, '
        'one step ≤ its last value + 1 mN·m; vehicle on baseline + L1'),
    'test_faults_graph.py::test_flight_goes_on_after_every_kill': (
        'l1_node, accel_estimator_node, feedforward_node killed in turn',
        'lockstep does not stall (waits its timeout for a dead publisher until DDS drops it); '
        'vehicle still flying, |pitch| < 0.05 rad, altitude > 0.95 m'),
    'test_faults_graph.py::test_commands_fly_only_once_armed_through_the_service': (
        'cmd/pose and control/feedforward to a landed, disarmed sim_node; then the arm service',
        'ignored while disarmed (motors off, on its gear); armed only by the service, then '
        'the setpoints fly it'),
    'test_faults_graph.py::test_servo_commands_are_ignored_while_disarmed': (
        'arm/command to a disarmed sim_node',
        'ignored: the firmware takes servo commands only while armed (counted)'),
    'test_crazyflie_bridge.py::test_lost_odom_holds_then_lands_under_control_and_disarms': (
        'Vicon dark behind bridge_node (virtual Crazyflie over cflib, mid-hover)',
        'holds the target 1 s, then lands at 0.3 m/s on the vehicle\'s own estimate '
        '(stateEstimate log), |v_z| < 1 m/s, disarms at touchdown; returning poses and a new '
        'cmd/pose do not resume the mission'),
    'test_crazyflie_bridge.py::test_link_pause_mid_flight_reconnects_and_resumes': (
        'radio link silent for 1 s mid-flight (virtual Crazyflie stops answering)',
        'bridge_node reconnects with backoff in the same process, diagnostics count the loss; '
        'log stream and setpoints resume, stamps never go backwards, vehicle still flying'),
    'test_crazyflie_bridge.py::test_a_stale_torque_command_goes_to_zero_within_its_timeout': (
        'one control/feedforward message, then nothing (bridge_node)',
        'held while fresh, zero in the app-channel packets within torque_timeout_s'),
    'test_nodes_bad_input.py::test_mocap_node_bad_input': (
        f'mocap_node: {_MATRIX}', _KEPT),
    'test_nodes_bad_input.py::test_accel_estimator_node_bad_input': (
        f'accel_estimator_node: {_MATRIX}', _KEPT),
    'test_nodes_bad_input.py::test_feedforward_node_bad_input': (
        f'feedforward_node: {_MATRIX}', _KEPT),
    'test_nodes_bad_input.py::test_l1_node_bad_input': (f'l1_node: {_MATRIX}', _KEPT),
    'test_nodes_cli.py::test_bad_params_file_refuses_to_start': (
        'params file: unknown key, wrong type, out of range, bad choice, broken YAML',
        'the node refuses to start (exit 2) naming the key and the reason'),
    'test_nodes_cli.py::test_bad_yaml_cross_check_and_vehicle_config_refuse': (
        'inconsistent parameters (cross-check), invalid vehicle config',
        'refuses to start with the reason'),
    'test_nodes_cli.py::test_bad_runtime_set_parameters_refused_and_nothing_changes': (
        'bad runtime set_parameters', 'refused with the reason; nothing changes'),
    'test_security_posture.py::test_enforced_security_refuses_to_run_insecure': (
        'SROS2 enclave requested (--enclave) with the PyPI Fast DDS',
        'node creation refused: the wheel is built without the security plugins, so a node '
        'told to enforce security never runs unencrypted'),
    'test_security_posture.py::test_bench_default_keeps_dds_on_this_host': (
        'bench defaults', 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: DDS stays on the host'),
}


def run_pytest(files=PYTEST_FILES, *, xml_path: Path) -> dict[str, list[str]]:
    """Run pytest on ``files``; return test id (file::function) → outcome of each case
    ('passed', 'failed', 'xfailed', 'skipped')."""
    xml_path.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                    f'--junitxml={xml_path}', *files], cwd=REPO, check=False)
    return parse_junit(xml_path)


def parse_junit(xml_path: Path) -> dict[str, list[str]]:
    """Outcomes per test function from a pytest JUnit XML file."""
    out: dict[str, list[str]] = defaultdict(list)
    for case in ET.parse(xml_path).getroot().iter('testcase'):
        module = case.get('classname', '').rsplit('.', 1)[-1]
        key = f'{module}.py::{case.get("name", "").split("[", 1)[0]}'
        kids = {c.tag: c for c in case}
        if 'failure' in kids or 'error' in kids:
            outcome = 'failed'
        elif 'skipped' in kids:
            skipped = kids['skipped']
            outcome = 'xfailed' if 'xfail' in (skipped.get('type', '') +
                                              skipped.get('message', '')) else 'skipped'
        else:
            outcome = 'passed'
        out[key].append(outcome)
    return dict(out)


def _result(outcomes: list[str] | None) -> str:
    if not outcomes:
        return 'not run'
    n = len(outcomes)
    counts = {o: outcomes.count(o) for o in ('passed', 'failed', 'xfailed', 'skipped')}
    if counts['failed']:
        return f'**FAIL** ({counts["failed"]}/{n})'
    if counts['xfailed']:
        return 'known miss (xfail)'
    return 'pass' if n == 1 else f'pass ({counts["passed"]}/{n} cases)'


def _cell(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def headless_rows(results) -> list[str]:
    rows = []
    for r in results:
        verdict = 'pass' if r.passed else ('known miss (xfail)' if 'xfail' in r.test
                                           else '**FAIL**')
        checks = '; '.join(str(c) + ('' if c.ok else ' ✗') for c in r.checks)
        rows.append(f'| {_cell(r.name + ": " + r.injected)} | {_cell(r.outcome)} | '
                    f'{_cell(checks)} | {verdict} | `{r.test.split(" ")[0]}` |')
    return rows


def pytest_rows(outcomes: dict[str, list[str]] | None) -> list[str]:
    rows = []
    for test, (tried, happens) in PYTEST_ROWS.items():
        res = _result((outcomes or {}).get(test))
        rows.append(f'| {_cell(tried)} | {_cell(happens)} | asserted by the test | {res} | '
                    f'`{test}` |')
    return rows


def table(results, outcomes, soak_md: Path | None) -> str:
    head = ['| inputs tried / fault injected | what happened | pass criterion (measured) | '
            'result | test |', '|---|---|---|---|---|']
    lines = ['Headless cases: closed-loop simulation (MuJoCo plant, firmware, in-process '
             'graph), deterministic; ROS rows: the nodes as processes, sim_node in lockstep. '
             'Generated by `python -m aerial_manipulator.tools.faults_table`.', '', *head,
             *headless_rows(results), *pytest_rows(outcomes)]
    if soak_md is not None and soak_md.exists():
        text = soak_md.read_text()
        first = text.splitlines()[0]
        verdict = 'pass' if 'non-zero: none' in text else 'see soak'
        lines.append(f'| soak: long lockstep flight through the five-process graph | '
                     f'{_cell(first)} RSS/CPU per process and drops in `{soak_md}` | flat '
                     f'memory, zero losses on the control path | {verdict} | '
                     f'`aerial_manipulator/bench/soak.py` |')
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    from aerial_manipulator.sim.config import load_sim_config
    from aerial_manipulator.sim.faults import run_cases
    from aerial_manipulator.vehicle_config import load_vehicle_config
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', type=Path, default=Path('out/faults'), help='output directory')
    ap.add_argument('--no-pytest', action='store_true', help='headless cases only')
    ap.add_argument('--junit', type=Path, nargs='+', default=None,
                    help='reuse these pytest JUnit XML files instead of running pytest (a '
                         'later file\'s outcome of a test replaces an earlier one\'s)')
    ap.add_argument('--soak', type=Path, default=Path('docs/soak.md'),
                    help='soak summary to reference')
    ap.add_argument('--write', action='store_true',
                    help=f'replace the table in {DOC.relative_to(REPO)}')
    args = ap.parse_args(argv)
    results = run_cases(load_vehicle_config(), load_sim_config())
    if args.junit is not None:
        outcomes = {}
        for xml in args.junit:
            outcomes.update(parse_junit(xml))
    else:
        outcomes = None if args.no_pytest else run_pytest(xml_path=args.out / 'pytest.xml')
    text = table(results, outcomes, args.soak)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'table.md').write_text(text)
    print(text)
    if args.write:
        DOC.write_text(replace_in(DOC.read_text(), text))
        print(f'updated {DOC}', file=sys.stderr)
    return 0


def replace_in(doc: str, new_table: str) -> str:
    """``doc`` with the block between :data:`BEGIN` and :data:`END` replaced by ``new_table``."""
    if BEGIN not in doc or END not in doc:
        raise ValueError(f'{DOC.name} has no {BEGIN} ... {END} block')
    head, rest = doc.split(BEGIN, 1)
    return f'{head}{BEGIN}\n{new_table.strip()}\n{END}{rest.split(END, 1)[1]}'


if __name__ == '__main__':
    raise SystemExit(main())
