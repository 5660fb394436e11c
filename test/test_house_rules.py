"""House rules that hold for every module: no module over 600 lines unless its first line says it
is generated or unrolled, and one docstring style (reST with ``:param name:`` fields; no numpy
``Parameters`` / ``----------`` or Google ``Args:`` sections)."""
from __future__ import annotations

import re

import pytest
from conftest import REPO

SOURCES = sorted(p for d in ('jackknife_ros', 'sim_nodes', 'test', 'bench', 'docs') for p in (REPO / d).rglob('*.py'))
MAX_LINES = 600
#: What a longer module's first line must say.
EXEMPT = re.compile(r'\b(generated|unrolled)\b', re.I)
FOREIGN_SECTION = re.compile(r'^\s*(?:(?:Parameters|Returns|Raises|Yields)\n\s*-{3,}|(?:Args|Arguments|Returns|Raises|Yields):)$',
                             re.M)


@pytest.mark.parametrize('path', SOURCES, ids=lambda p: str(p.relative_to(REPO)))
def test_module_length(path):
    lines = path.read_text(encoding='utf-8').splitlines()
    assert len(lines) <= MAX_LINES or EXEMPT.search(lines[0]), \
        f'{len(lines)} lines: split it along its seams (or say in line 1 that it is generated/unrolled)'


@pytest.mark.parametrize('path', SOURCES, ids=lambda p: str(p.relative_to(REPO)))
def test_one_docstring_style(path):
    text = path.read_text(encoding='utf-8')
    hit = FOREIGN_SECTION.search(text)
    assert hit is None, f'line {text[:hit.start()].count(chr(10)) + 2}: use :param name: fields'


def test_the_rules_catch_what_they_forbid():
    assert FOREIGN_SECTION.search('    """Do.\n\n    Parameters\n    ----------\n    x : a\n')
    assert FOREIGN_SECTION.search('    """Do.\n\n    Args:\n        x: a\n')
    assert not FOREIGN_SECTION.search('    """Do.\n\n    :param x: a\n')
    assert EXEMPT.search('"""Unrolled kernels of the observer.') and not EXEMPT.search('"""The observer.')
