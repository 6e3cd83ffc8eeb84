"""DDP: `torchrun --nproc_per_node 2 -m ldyno.cli train` on CPU (gloo); both ranks end with the same weights."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys

import pytest
import yaml

from ldyno.model.checkpoint import load_checkpoint, model_from_checkpoint, weights_sha256

TINY_MODEL = {"input_width": 32, "input_height": 24, "encoder_channels": [8, 8], "stride": 8, "feature_channels": 16,
              "attention_heads": 2, "attention_ff": 32, "descriptor_dim": 16, "lstm_hidden": 16}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("objective", ["consistency", "pose+consistency"])
def test_two_cpu_processes_hold_the_same_weights(tiny_euroc, tmp_path, objective):
    # consistency (the default) leaves PoseNet's parameters without gradients: DDP refused that until session 25
    seq = tiny_euroc(n_frames=14, extras=True)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"model": TINY_MODEL, "window": 3, "batch_size": 2, "objective": objective}))
    out = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(_free_port()), "-m", "ldyno.cli", "train", "--dataset", "euroc", "--path", str(seq),
           "--epochs", "2", "--config", str(cfg), "--device", "cpu", "--quiet", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    found = dict(re.findall(r"rank (\d)/2: final weights sha256 ([0-9a-f]{64})", proc.stderr))
    assert set(found) == {"0", "1"}, proc.stderr[-3000:]
    assert found["0"] == found["1"]
    ckpt = load_checkpoint(out / "checkpoint.pt")
    assert weights_sha256(model_from_checkpoint(ckpt, out)) == found["0"]
    assert ckpt["epoch"] == 2 and len(ckpt["log"]) == 2
    # the weights moved away from the seeded initialisation (training happened)
    import torch
    from ldyno.model import LdynoNet, ModelConfig
    from ldyno.config import merge
    torch.manual_seed(0)
    assert weights_sha256(LdynoNet(merge(ModelConfig(), TINY_MODEL))) != found["0"]
