"""train --device: auto picks CUDA only when torch sees it; cuda without a GPU is one line, exit 2."""
import numpy as np
import pytest
import torch

from dkmpc_model.training import device

NO_GPU = not torch.cuda.is_available()


def test_resolve_picks_cuda_only_when_there_is_one():
    assert device.resolve_device('auto', cuda_available=False) == 'cpu'
    assert device.resolve_device('auto', cuda_available=True) == 'cuda'
    assert device.resolve_device('cpu', cuda_available=True) == 'cpu'
    assert device.resolve_device('cuda', cuda_available=True) == 'cuda'
    with pytest.raises(device.DeviceError, match=r'^--device cuda: torch .* sees no GPU .*use --device auto or cpu$'):
        device.resolve_device('cuda', cuda_available=False)
    with pytest.raises(device.DeviceError, match='choose one of auto, cpu, cuda'):
        device.resolve_device('gpu')


@pytest.fixture(scope='module')
def small_bag(tmp_path_factory):
    from dkmpc_model.data.collect_sim import collect
    bag = tmp_path_factory.mktemp('device') / 'bag'
    collect(bag, 1200, seed=2, progress=False)
    return bag


TINY = ['--kind', 'deep', '--epochs', '1', '--widths', '16', '--latent', '4', '--no-progress', '--threads', '1']


@pytest.mark.skipif(not NO_GPU, reason='this machine has a GPU')
def test_cuda_without_a_gpu_is_one_line_and_exit_2_before_reading_bags(tmp_path, capsys):
    from dkmpc_model import train_cli
    assert train_cli.main([str(tmp_path / 'no_bag_needed'), '--out', str(tmp_path / 'm.npz'), '--device', 'cuda',
                           *TINY]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('train: error: --device cuda: torch '), err
    assert not (tmp_path / 'm.npz').exists()


@pytest.mark.skipif(not NO_GPU, reason='this machine has a GPU')
def test_auto_trains_on_the_cpu_here_and_gives_the_cpu_model(small_bag, tmp_path, capsys):
    from dkmpc_model import train_cli
    from dkmpc_model.models.koopman_model import load_model
    assert train_cli.main([str(small_bag), '--out', str(tmp_path / 'auto.npz'), '--device', 'auto', *TINY]) == 0
    assert 'training the deep Koopman model on cpu' in capsys.readouterr().out
    assert train_cli.main([str(small_bag), '--out', str(tmp_path / 'cpu.npz'), '--device', 'cpu', *TINY]) == 0
    auto, cpu = load_model(tmp_path / 'auto.npz'), load_model(tmp_path / 'cpu.npz')
    assert auto.metadata['training']['device'] == 'cpu' and 'device' not in auto.metadata['options']
    assert auto.model_id == cpu.model_id
    np.testing.assert_array_equal(auto.A, cpu.A)


@pytest.mark.skipif(NO_GPU, reason='needs a CUDA GPU (run on a machine with one)')
def test_cuda_trains_and_writes_a_cpu_loadable_model(small_bag, tmp_path):
    from dkmpc_model import train_cli
    from dkmpc_model.models.koopman_model import load_model
    assert train_cli.main([str(small_bag), '--out', str(tmp_path / 'gpu.npz'), '--device', 'cuda', *TINY]) == 0
    m = load_model(tmp_path / 'gpu.npz')
    assert m.metadata['training']['device'] == 'cuda' and np.all(np.isfinite(m.A))
