"""The root README against the code, so that it cannot drift: its executables table lists exactly each
package's console entry points, and its interface list names every field of every dkmpc_msgs .msg/.srv
(with the field's type where it gives one)."""
import ast
import configparser
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / 'README.md'
MSGS = ROOT / 'src' / 'dkmpc_msgs'
TABLE = '## Packages and executables'
INTERFACES = 'Interfaces (`dkmpc_msgs`'


def section(text, heading):
    """The lines under a '## ' heading, up to the next heading of the same level."""
    lines = text.splitlines()
    assert heading in lines, f'README.md has no heading {heading!r} (this test reads it)'
    start = lines.index(heading) + 1
    level = heading.split()[0] + ' '
    end = next((i for i in range(start, len(lines)) if lines[i].startswith(level)), len(lines))
    return lines[start:end]


def readme_executables():
    """{package: [executables]} from the table under "Packages and executables"."""
    rows = {}
    for line in section(README.read_text(), TABLE):
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) < 2 or not re.fullmatch(r'`\w+`', cells[0]):
            continue
        rows[cells[0].strip('`')] = re.findall(r'`([^`]+)`', cells[1])
    return rows


def entry_points(pkg_dir):
    """The console_scripts names of a package: setup.py's entry_points and setup.cfg's, in file order."""
    names = []
    setup_py = pkg_dir / 'setup.py'
    if setup_py.is_file():
        for node in ast.walk(ast.parse(setup_py.read_text())):
            if isinstance(node, ast.keyword) and node.arg == 'entry_points':
                scripts = ast.literal_eval(node.value).get('console_scripts', [])
                names += [s.split('=')[0].strip() for s in scripts]
    setup_cfg = pkg_dir / 'setup.cfg'
    if setup_cfg.is_file():
        cfg = configparser.ConfigParser()
        cfg.read(setup_cfg)
        if cfg.has_option('options.entry_points', 'console_scripts'):
            names += [s.split('=')[0].strip()
                      for s in cfg.get('options.entry_points', 'console_scripts').splitlines() if s.strip()]
    return names


def packages():
    return sorted(p.parent.name for p in ROOT.glob('src/*/package.xml'))


def test_the_executables_table_lists_each_packages_entry_points():
    table = readme_executables()
    assert sorted(table) == packages(), f'README "{TABLE[3:]}": packages {sorted(table)}, src/ has {packages()}'
    for pkg in packages():
        want = entry_points(ROOT / 'src' / pkg)
        assert sorted(table[pkg]) == sorted(want), \
            f'README "{TABLE[3:]}", {pkg}: lists {table[pkg]}, its setup.py has {want}'


def interface_fields(path):
    """[(type, name)] of a .msg or .srv file, request and response together."""
    fields = []
    for line in path.read_text().splitlines():
        line = line.split('#')[0].strip()
        if line and line != '---':
            typ, name = line.split()[:2]
            fields.append((typ, name))
    return fields


def interfaces():
    return sorted(f'{p.parent.name}/{p.stem}' for p in [*MSGS.glob('msg/*.msg'), *MSGS.glob('srv/*.srv')])


def readme_interfaces():
    """{'msg/Name': [backticked phrases]} from the bullets after 'Interfaces (`dkmpc_msgs`...'."""
    lines = README.read_text().splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith(INTERFACES)), None)
    assert start is not None, f'README.md has no line starting {INTERFACES!r} (this test reads the list after it)'
    bullets, current = {}, None
    for line in lines[start + 1:]:
        if not line.strip():
            break
        if line.startswith('- '):
            m = re.match(r'- `((?:msg|srv)/\w+)`', line)
            assert m, f'README interface bullet does not start with `msg/Name` or `srv/Name`: {line!r}'
            current = bullets.setdefault(m.group(1), [])
        assert current is not None, f'README: text before the first interface bullet: {line!r}'
        current += re.findall(r'`([^`]+)`', line)
    return bullets


def test_the_readme_describes_every_interface():
    assert sorted(readme_interfaces()) == interfaces()


@pytest.mark.parametrize('name', interfaces())
def test_the_readme_names_every_field_of_the_interface(name):
    kind, stem = name.split('/')
    described = readme_interfaces().get(name, [])
    named = {}
    for phrase in described:
        words = phrase.split()
        named.setdefault(words[-1], set()).add(words[0] if len(words) == 2 else None)
    fields = interface_fields(MSGS / kind / f'{stem}.{kind}')
    missing = [f for _, f in fields if f not in named]
    assert not missing, f'README "{INTERFACES}...": {name} does not name {missing}'
    wrong = [f'{typ} {f} (README: {t})' for typ, f in fields for t in named[f] - {None} if t != typ]
    assert not wrong, f'README: {name}: wrong types {wrong}'
