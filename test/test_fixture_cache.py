"""The cache of the slow session fixtures (dkmpc_testing.cached_fixture): built once per digest of the
sources, built again after a failed build, and the digest follows every source but the tests."""
import os
import time

import pytest

import dkmpc_testing


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setattr(dkmpc_testing, 'FIXTURE_CACHE', tmp_path / 'cache')
    monkeypatch.setattr(dkmpc_testing, 'REPO', tmp_path / 'repo')
    (tmp_path / 'repo' / 'src' / 'pkg' / 'pkg').mkdir(parents=True)
    (tmp_path / 'repo' / 'src' / 'pkg' / 'test').mkdir()
    return tmp_path


def test_a_fixture_is_built_once_per_key_and_again_after_a_failed_build(cache):
    builds = []

    def build(folder):
        builds.append(folder)
        (folder / 'model.npz').write_text('m')
    a = dkmpc_testing.cached_fixture('m', 'k1', build)
    assert dkmpc_testing.cached_fixture('m', 'k1', build) == a and len(builds) == 1
    assert (a / 'model.npz').read_text() == 'm'
    dkmpc_testing.cached_fixture('m', 'k2', build)
    assert len(builds) == 2

    def broken(folder):
        (folder / 'half').write_text('')
        raise RuntimeError('cut off')
    with pytest.raises(RuntimeError):
        dkmpc_testing.cached_fixture('m', 'k3', broken)
    b = dkmpc_testing.cached_fixture('m', 'k3', build)
    assert not (b / 'half').exists() and (b / 'model.npz').exists()


def test_the_digest_follows_the_sources_and_the_arguments_not_the_tests(cache):
    src = cache / 'repo' / 'src' / 'pkg'
    (src / 'pkg' / 'core.py').write_text('x = 1\n')
    (src / 'test' / 'test_core.py').write_text('t = 1\n')
    d0 = dkmpc_testing.source_digest(['pkg'], 'seed 3')
    assert dkmpc_testing.source_digest(['pkg'], 'seed 3') == d0
    assert dkmpc_testing.source_digest(['pkg'], 'seed 4') != d0
    (src / 'test' / 'test_core.py').write_text('t = 2\n')
    assert dkmpc_testing.source_digest(['pkg'], 'seed 3') == d0
    (src / 'pkg' / 'core.py').write_text('x = 2\n')
    assert dkmpc_testing.source_digest(['pkg'], 'seed 3') != d0
    (src / 'pkg' / 'core.py').write_text('x = 1\n')
    (src / 'pkg' / 'settings.yaml').write_text('a: 1\n')
    assert dkmpc_testing.source_digest(['pkg'], 'seed 3') != d0


def test_a_build_removes_the_folders_of_its_name_unused_for_a_day(cache):
    make = lambda folder: (folder / 'bag').write_text('b')
    old = dkmpc_testing.cached_fixture('bag', 'old', make)
    used = dkmpc_testing.cached_fixture('bag', 'used', make)
    other = dkmpc_testing.cached_fixture('model', 'old', make)
    two_days_ago = time.time() - 2 * 86400
    for f in (old, used, other):
        os.utime(f / '.complete', (two_days_ago, two_days_ago))
    assert dkmpc_testing.cached_fixture('bag', 'used', make) == used        # a use marks it used
    dkmpc_testing.cached_fixture('bag', 'new', make)
    assert not old.exists() and used.exists() and other.exists()


def test_every_test_that_needs_the_trained_model_is_marked_slow(request):
    """conftest's hook: `--fast` never builds the small bag or model (about 40 s from nothing)."""
    needs = [item for item in request.session.items
             if {'small_bag', 'small_models'} & set(getattr(item, 'fixturenames', ()))]
    assert all(item.get_closest_marker('slow') for item in needs), [i.nodeid for i in needs
                                                                    if not i.get_closest_marker('slow')]
