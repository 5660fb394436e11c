"""The README's headline results are generated from the studies' output (docs/gen_readme_results.py)."""
from __future__ import annotations

import runpy
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
GENERATOR = runpy.run_path(str(REPO / 'docs' / 'gen_readme_results.py'))


def test_readme_results_are_generated_from_the_study_output():
    text = (REPO / 'README.md').read_text(encoding='utf-8')
    assert GENERATOR['render'](text) == text, 'run: python docs/gen_readme_results.py'
    for name, make in GENERATOR['BLOCKS'].items():
        # every block has its source in docs/ and stands in the README as generated
        body = make()
        assert f'<!-- results:{name} -->\n' in text and body.split(' ')[1] in text, name


def test_a_stale_result_is_detected():
    text = (REPO / 'README.md').read_text(encoding='utf-8')
    start = text.index('<!-- results:brake-in-turn -->\n') + len('<!-- results:brake-in-turn -->\n')
    stale = text[:start] + '* Brake-in-turn matrix: 6 of 16 jackknife (typed by hand).\n' + \
        text[text.index('<!-- /results:brake-in-turn -->'):]
    assert stale != text and GENERATOR['render'](stale) == text
