#!/usr/bin/env python3
"""Independent NumPy (float64) implementation of the TA-PPO networks of `models/` for parity.

Reads the fixture written by `cargo run -p aeronav-models --example parity_fixture`
(weights and inputs as safetensors, parsed here from the format itself, not with our Rust
reader), runs the TPM, actor, critic, the VAE detector and the per-channel VAEs from the config stored in the weights
file's metadata, and writes `parity_reference.json`, which `models/tests/parity.rs` compares
against on every `cargo test`.

    python3 python/parity/models_parity.py models/tests/data

Needs only NumPy (PyTorch is ~5 GB here; this script follows the same math written out).
"""
import json
import math
import struct
import sys
from pathlib import Path

import numpy as np


def read_safetensors(path):
    raw = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    meta = header.pop("__metadata__", {})
    data = raw[8 + n:]
    out = {}
    for name, e in header.items():
        assert e["dtype"] == "F32", name
        s, t = e["data_offsets"]
        out[name] = np.frombuffer(data[s:t], dtype="<f4").astype(np.float64).reshape(e["shape"])
    return meta, out


ERF = np.vectorize(math.erf)


def gelu(x):
    return 0.5 * x * (1.0 + ERF(x / math.sqrt(2.0)))


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


class Net:
    def __init__(self, w, cfg):
        self.w = w
        self.cfg = cfg

    def lin(self, name, x):
        return x @ self.w[name + ".weight"].T + self.w[name + ".bias"]

    def ln(self, name, x, eps):
        mu = x.mean(-1, keepdims=True)
        var = ((x - mu) ** 2).mean(-1, keepdims=True)
        return (x - mu) / np.sqrt(var + eps) * self.w[name + ".weight"] + self.w[name + ".bias"]

    def tokens(self, inp):
        c = self.cfg["encoder"]
        b = inp["lidar"].shape[0]
        gx, gy, gz = c["lidar_grid"]
        px, py, pz = c["lidar_patch"]
        nx, ny, nz = gx // px, gy // py, gz // pz
        lid = inp["lidar"].reshape(b, nx, px, ny, py, nz, pz).transpose(0, 1, 3, 5, 2, 4, 6)
        lid = self.lin("vit.tok_lidar.proj", lid.reshape(b, nx * ny * nz, px * py * pz))
        (w, h), p, ch = c["camera_res"], c["camera_patch"], c["camera_channels"]
        cam = inp["camera"].reshape(b, h // p, p, w // p, p, ch).transpose(0, 1, 3, 2, 4, 5)
        cam = self.lin("vit.tok_rgbd.proj", cam.reshape(b, (h // p) * (w // p), p * p * ch))
        imu = self.lin("vit.tok_imu.fc2", gelu(self.lin("vit.tok_imu.fc1", inp["imu"])))[:, None]
        rad = self.lin("vit.tok_radiation.fc2", gelu(self.lin("vit.tok_radiation.fc1", inp["radiation"])))[:, None]
        toks, start = [], 0
        pos = self.w["vit.pos_embed"]
        for t in (lid, cam, imu, rad):
            toks.append(t + pos[:, start:start + t.shape[1]])
            start += t.shape[1]
        return toks

    def encode(self, x):
        c = self.cfg["encoder"]
        eps, heads = c["ln_eps"], c["n_heads"]
        attn_maps = []
        for i in range(c["n_layers"]):
            p = f"vit.layer{i}"
            b, t, d = x.shape
            dk = d // heads
            qkv = self.lin(p + ".attn.qkv", self.ln(p + ".ln1", x, eps))
            qkv = qkv.reshape(b, t, 3, heads, dk).transpose(2, 0, 3, 1, 4)
            q, k, v = qkv[0], qkv[1], qkv[2]
            s = q @ k.transpose(0, 1, 3, 2) / math.sqrt(dk)
            s = np.exp(s - s.max(-1, keepdims=True))
            a = s / s.sum(-1, keepdims=True)
            attn_maps.append(a)
            ctx = (a @ v).transpose(0, 2, 1, 3).reshape(b, t, d)
            x = x + self.lin(p + ".attn.out", ctx)
            h = gelu(self.lin(p + ".mlp.fc1", self.ln(p + ".ln2", x, eps)))
            x = x + self.lin(p + ".mlp.fc2", h)
        return self.ln("vit.ln_f", x, eps), attn_maps

    def vae_score(self, z, group=None):
        """The VAE on z_perct, or (`group` = g) channel g's VAE of the grouped channel VAEs,
        whose weights are `[G, in, out]` and biases `[G, 1, out]`."""
        if group is None:
            lin = self.lin
            p = "vae"
        else:
            def lin(name, x):
                return x @ self.w[name + ".weight"][group] + self.w[name + ".bias"][group, 0]
            p = "channel_vae"
        h = np.maximum(lin(p + ".enc", z), 0.0)
        mu, lv = lin(p + ".mu", h), lin(p + ".logvar", h)
        zhat = lin(p + ".dec2", np.maximum(lin(p + ".dec1", mu), 0.0))
        recon = ((z - zhat) ** 2).sum(-1)
        kl = 0.5 * (mu ** 2 + np.exp(lv) - 1.0 - lv).sum(-1)
        return recon + kl

    def actor(self, z, a):
        mean = self.lin("actor.mean", np.tanh(self.lin("actor.fc", z)))
        ls = self.w["actor.log_std"]
        lp = (-0.5 * ((a - mean) / np.exp(ls)) ** 2 - ls - 0.5 * math.log(2 * math.pi)).sum(-1)
        return mean, lp

    def critic_sequence(self, zs):
        hdim = self.cfg["actor_critic"]["lstm_hidden"]
        b = zs.shape[1]
        h, c = np.zeros((b, hdim)), np.zeros((b, hdim))
        values = []
        for z in zs:
            x = np.tanh(self.lin("critic.fc", z))
            g = self.lin("critic.lstm.ih", x) + self.lin("critic.lstm.hh", h)
            i, f = sigmoid(g[:, :hdim]), sigmoid(g[:, hdim:2 * hdim])
            gg, o = np.tanh(g[:, 2 * hdim:3 * hdim]), sigmoid(g[:, 3 * hdim:])
            c = f * c + i * gg
            h = o * np.tanh(c)
            values.append(self.lin("critic.head", h)[:, 0])
        return np.stack(values)


def main(d):
    d = Path(d)
    meta, w = read_safetensors(d / "parity_weights.safetensors")
    cfg = json.loads(meta["aeronav.config"])
    enc = dict(cfg["encoder"])
    enc.pop("kind")
    cfg["encoder"] = enc
    _, inp = read_safetensors(d / "parity_inputs.safetensors")
    net = Net(w, cfg)
    toks = net.tokens(inp)
    h, attn = net.encode(np.concatenate(toks, axis=1))
    z = h.mean(1)
    # Each modality's latent: the last layer's tokens of that modality, pooled.
    per, start = [], 0
    for t in toks:
        per.append(h[:, start:start + t.shape[1]].mean(1))
        start += t.shape[1]
    mean, lp = net.actor(z, inp["action"])
    zs = np.stack([z, 0.5 * z, z])
    ref = {
        "z_perct": z.tolist(),
        "attention_layer0": attn[0].tolist(),
        "actor_mean": mean.tolist(),
        "actor_log_prob": lp.tolist(),
        "critic_values": net.critic_sequence(zs).tolist(),
        "score_overall": net.vae_score(z).tolist(),
        "score_channel": np.stack([net.vae_score(p, g) for g, p in enumerate(per)], axis=1).tolist(),
    }
    (d / "parity_reference.json").write_text(json.dumps(ref))
    print(f"wrote {d / 'parity_reference.json'}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "models/tests/data")
