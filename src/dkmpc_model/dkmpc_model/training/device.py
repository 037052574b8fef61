"""Which torch device `train --device` means (no work done here: torch is asked, nothing moved).

auto: CUDA when torch sees a GPU, else the CPU.  cuda without a GPU is an error, never a silent
CPU run: whoever asked for the GPU meant it.  The model file does not depend on the device (the
network is brought back to the CPU before it is written).
"""
CHOICES = ('auto', 'cpu', 'cuda')


class DeviceError(ValueError):
    """A device that cannot be used; the message is one line for the user."""


def resolve_device(choice: str, cuda_available=None) -> str:
    """'auto' | 'cpu' | 'cuda' -> 'cpu' or 'cuda'.  cuda_available: injected by tests; default torch's."""
    if choice not in CHOICES:
        raise DeviceError(f"--device {choice!r}: choose one of {', '.join(CHOICES)}")
    if cuda_available is None:
        import torch
        cuda_available = torch.cuda.is_available()
    if choice == 'cpu' or (choice == 'auto' and not cuda_available):
        return 'cpu'
    if not cuda_available:
        import torch
        why = 'this torch is built without CUDA' if torch.version.cuda is None else 'no CUDA GPU is visible'
        raise DeviceError(f'--device cuda: torch {torch.__version__} sees no GPU ({why}); use --device auto or cpu')
    return 'cuda'
