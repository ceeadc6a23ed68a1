"""The README and docs/ stay true: every command they name exists, every relative link
resolves, and the generated tables are what their generators print."""
from __future__ import annotations

import importlib.metadata
import importlib.util
import re
from pathlib import Path

import pytest

from aerial_manipulator.tools import readme_tables
from conftest import REPO

PAGES = [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]
#: Programs a page may name that are not this package's: the system's and ROS' own.
FOREIGN = {'python', 'python3', 'colcon', 'ros2', 'source', 'taskset', 'ip', 'pip', 'git',
           'fast-discovery-server', 'cd', 'export', 'sudo', 'tc',
           'cfloader'}   # cfloader: Bitcraze's flasher, from cfclient (not a dependency)


def _console_scripts() -> set[str]:
    dist = importlib.metadata.distribution('aerial_manipulator')
    return {ep.name for ep in dist.entry_points if ep.group == 'console_scripts'}


def _commands(text: str) -> list[str]:
    """Command lines a page shows: each line of a fenced code block, and each inline code
    span that carries an option (`` `flight --composed` ``)."""
    out = []
    for block in re.findall(r'```[^\n]*\n(.*?)```', text, re.S):
        if '─' not in block:                  # a diagram, not commands
            out += [ln.strip() for ln in block.splitlines() if ln.strip()]
    spans = re.findall(r'`([^`\n]+)`', re.sub(r'```.*?```', '', text, flags=re.S))
    out += [s.strip() for s in spans if re.search(r'\s-{1,2}[a-z]', s)]
    return out


@pytest.mark.parametrize('page', PAGES, ids=lambda p: p.name)
def test_every_python_module_named_exists(page):
    text = page.read_text()
    modules = set(re.findall(r'python3? -m ([A-Za-z_][\w.]*)', text))
    missing = [m for m in sorted(modules) if importlib.util.find_spec(m) is None]
    assert not missing, f'{page.name} names modules that do not exist: {missing}'


@pytest.mark.parametrize('page', PAGES, ids=lambda p: p.name)
def test_every_executable_named_exists(page):
    """The first word of every command shown, the executables of ``ros2 run`` lines and of
    the README's node table, and ``run.py``'s jobs are real."""
    text = page.read_text()
    scripts = _console_scripts()
    named = set(re.findall(r'ros2 run aerial_manipulator (\w+)', text))
    for cmd in _commands(text):
        first = cmd.split()[0]
        if first in FOREIGN or '/' in first or '=' in first or first.startswith(('.', '<', '-')):
            continue
        named.add(first)
    table = re.search(r'^\| executable \|.*?(?=\n\n)', text, re.M | re.S)
    for row in re.findall(r'^\| (`[^|]+`) \|', table.group(0) if table else '', re.M):
        named.update(re.findall(r'`(\w+)`', row))
    missing = sorted(n for n in named if n not in scripts)
    assert not missing, f'{page.name} names executables that are not installed: {missing}'
    import run
    jobs = set(re.findall(r'python3 run\.py (\w+)', text))
    assert jobs <= set(run.JOBS), f'{page.name}: run.py has no job {sorted(jobs - set(run.JOBS))}'


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    s = heading.strip().lower()
    s = re.sub(r'[^\w\- ]', '', s)
    return s.replace(' ', '-')


@pytest.mark.parametrize('page', PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    text = page.read_text()
    bad = []
    for target in re.findall(r'\]\(([^)\s]+)\)', text):
        if re.match(r'[a-z]+://', target) or target.startswith('mailto:'):
            continue
        path, _, anchor = target.partition('#')
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(target)
            continue
        if anchor and dest.suffix == '.md':
            slugs = {_slug(h) for h in re.findall(r'^#+ (.+)$', dest.read_text(), re.M)}
            if anchor not in slugs:
                bad.append(target)
    assert not bad, f'{page.name}: links that do not resolve: {bad}'


def test_parameter_table_matches_the_code():
    text = (REPO / 'docs' / 'parameters.md').read_text()
    block = text.split(readme_tables.BEGIN, 1)[1].split(readme_tables.END, 1)[0]
    assert block.strip() == readme_tables.table().strip(), \
        'docs/parameters.md is stale: python -m aerial_manipulator.tools.readme_tables --write'


FLIGHT_BEGIN, FLIGHT_END = '<!-- flight:begin -->', '<!-- flight:end -->'


def main_job_table(text: str) -> str:
    """The main job's ROS table as a page quotes it (between the flight markers)."""
    assert FLIGHT_BEGIN in text and FLIGHT_END in text, 'no main-job table'
    return text.split(FLIGHT_BEGIN, 1)[1].split(FLIGHT_END, 1)[0].strip()


PROGRAMME_BEGIN, PROGRAMME_END = '<!-- programme:begin -->', '<!-- programme:end -->'


def table_rows(table_md: str) -> dict[str, list[float]]:
    """The numeric cells of each row of a Markdown table, by its first cell."""
    rows = {}
    for line in table_md.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) > 1 and all(re.fullmatch(r'-?[\d.]+', c) for c in cells[1:]):
            rows[cells[0]] = [float(c) for c in cells[1:]]
    return rows


def programme_table(text: str) -> dict[str, list[float]]:
    """The main job's (the flight programme's) ROS table as the README quotes it."""
    assert PROGRAMME_BEGIN in text and PROGRAMME_END in text, 'no programme table'
    return table_rows(text.split(PROGRAMME_BEGIN, 1)[1].split(PROGRAMME_END, 1)[0])


def test_readme_quotes_the_programme_table_of_thesis_ch5():
    """The README's programme rows are docs/thesis_ch5.md's ROS columns (peak / RMS pitch,
    peak / RMS position), segment by segment; test_main_job.py holds them against a run."""
    readme = programme_table((REPO / 'README.md').read_text())
    ch5 = table_rows((REPO / 'docs' / 'thesis_ch5.md').read_text())
    assert len(readme) == 7, readme
    for name, row in readme.items():
        assert name in ch5, (name, sorted(ch5))
        assert ch5[name][:4] == row, (name, ch5[name], row)


def test_pages_exist_and_readme_is_a_page_not_a_notebook():
    """The README stays a user's page (≤ 250 lines); the measurements live in docs/."""
    for name in ('results', 'performance', 'reliability', 'architecture', 'parameters'):
        assert (REPO / 'docs' / f'{name}.md').is_file(), name
    assert len((REPO / 'README.md').read_text().splitlines()) <= 250


def test_reliability_page_quotes_the_generators_ros_rows():
    """Every ROS-graph row of the faults table generator is on docs/reliability.md with a
    passing result (the headless rows are checked by test_faults_sim.py, case by case)."""
    from aerial_manipulator.tools import faults_table
    text = (REPO / 'docs' / 'reliability.md').read_text()
    for test, (tried, happens) in faults_table.PYTEST_ROWS.items():
        cell = faults_table._cell
        head = f'| {cell(tried)} | {cell(happens)} | asserted by the test | '
        line = next((ln for ln in text.splitlines() if ln.startswith(head)), None)
        assert line is not None, f'docs/reliability.md has no row for {test}'
        assert line.endswith(f'| `{test}` |') and '| pass' in line, line
