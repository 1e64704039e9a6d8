import pickle
import random

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from edgeseg.config import load_profile  # noqa: E402
from edgeseg.errors import InputError  # noqa: E402
from edgeseg.train.checkpoint import (  # noqa: E402
    capture_rng_state,
    load_checkpoint,
    restore_rng_state,
    save_checkpoint,
)


def test_round_trip_rebuilds_the_profile(tmp_path):
    profile = load_profile("tiny", ["encoding.channels=h"])
    net = torch.nn.Conv2d(4, 6, 3)
    opt = torch.optim.SGD(net.parameters(), lr=0.1, momentum=0.9)
    net(torch.ones(1, 4, 5, 5)).sum().backward()
    opt.step()
    path = save_checkpoint(tmp_path / "run" / "last.pt", profile=profile, model=net.state_dict(),
                           step=7, optimizer=opt.state_dict(), extra={"stage": "rgbh"})
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]  # no temp files left
    ckpt = load_checkpoint(path)
    assert ckpt["profile"] == profile and ckpt["step"] == 7 and ckpt["extra"]["stage"] == "rgbh"
    other = torch.nn.Conv2d(4, 6, 3)
    other.load_state_dict(ckpt["model"])
    assert torch.equal(other.weight, net.weight)
    opt2 = torch.optim.SGD(other.parameters(), lr=0.1, momentum=0.9)
    opt2.load_state_dict(ckpt["optimizer"])
    assert torch.equal(opt2.state_dict()["state"][0]["momentum_buffer"],
                       opt.state_dict()["state"][0]["momentum_buffer"])


def test_rng_state_resumes_every_generator():
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    state = capture_rng_state()
    expected = (random.random(), np.random.rand(), torch.rand(1).item())
    random.seed(9)
    np.random.seed(9)
    torch.manual_seed(9)
    restore_rng_state(state)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == expected


class _Evil:
    def __reduce__(self):
        return (print, ("pickle code ran",))


def test_foreign_and_unsafe_files_are_refused(tmp_path):
    evil = tmp_path / "evil.pt"
    torch.save({"format": 1, "payload": _Evil()}, evil)
    with pytest.raises(InputError, match="weights_only=True"):
        load_checkpoint(evil)
    plain = tmp_path / "plain.pt"
    torch.save({"model": {}}, plain)
    with pytest.raises(InputError, match=r"missing \['format', 'edgeseg_version', 'profile', 'step'\]"):
        load_checkpoint(plain)
    (tmp_path / "junk.pt").write_bytes(pickle.dumps([1, 2], protocol=2))
    with pytest.raises(InputError):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(InputError, match="missing path"):
        load_checkpoint(tmp_path / "nothing.pt")
