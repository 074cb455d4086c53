"""Per-step random streams of an episode, for rules that draw (the sensor's channel).

Every episode has a stream key, drawn once from the episode's seed stream when it
starts (`episode_key`, docs/rules.md: Seeds and episodes). A rule that draws in step t
asks for `uniforms(key, t, purpose, n)`: a pure function of the key, the step and
the purpose, computed for the whole batch at once by Philox-4x32-10, the
counter-based generator of Salmon et al. (SC'11), whose counter is (t, purpose,
block, 0). So a step's draws depend on nothing but the episode's seed, the step and
what they are for: an episode replays exactly from its seed and actions, in a batch
or alone, and one rule drawing more never shifts another's draws.
"""

from __future__ import annotations

import numpy as np

SENSOR = 1
"""`purpose` of the sensor's draws."""
OBSTACLES = 2
"""`purpose` of the draws of an episode's random obstacles (`obstacles="random:N"`, at t = 0)."""
KEY_SPAWN = 1
"""Counter word that marks the derivation of an episode's stream key from its seed."""

_M0, _M1 = np.uint64(0xD2511F53), np.uint64(0xCD9E8D57)
_W0, _W1 = np.uint64(0x9E3779B9), np.uint64(0xBB67AE85)
_LOW = np.uint64(0xFFFFFFFF)
_SHIFT = np.uint64(32)


def philox4x32(counter: np.ndarray, key: np.ndarray, rounds: int = 10) -> np.ndarray:
    """Philox-4x32 of `counter` (..., 4) uint32 under `key` (..., 2) uint32 (broadcast).

    Returns (..., 4) uint32: four independent 32-bit words per counter. The words are
    carried in uint64, where a 32 x 32-bit product fits exactly.
    """
    c0, c1, c2, c3 = (np.asarray(counter[..., i], dtype=np.uint64) for i in range(4))
    k0 = np.asarray(key[..., 0], dtype=np.uint64)
    k1 = np.asarray(key[..., 1], dtype=np.uint64)
    for r in range(rounds):
        p0 = _M0 * c0
        p1 = _M1 * c2
        c0, c1, c2, c3 = (p1 >> _SHIFT) ^ c1 ^ k0, p1 & _LOW, (p0 >> _SHIFT) ^ c3 ^ k1, p0 & _LOW
        if r < rounds - 1:
            k0 = (k0 + _W0) & _LOW
            k1 = (k1 + _W1) & _LOW
    return np.stack([c0, c1, c2, c3], axis=-1).astype(np.uint32)


def uniforms(key: np.ndarray, t: np.ndarray, purpose: int, n: int) -> np.ndarray:
    """n uniforms in [0, 1) per env for step t: (B, n) float64.

    key: (B, 2) uint32 episode stream keys; t: (B,) int steps. Each uniform takes 53
    random bits (two 32-bit words), so it is exactly representable and never 1.
    """
    key = np.asarray(key, dtype=np.uint32)
    t = np.asarray(t, dtype=np.int64)
    B = len(t)
    blocks = -(-n // 2)  # two uniforms per Philox block of four words
    counter = np.zeros((B, blocks, 4), dtype=np.uint32)
    counter[..., 0] = t.astype(np.uint32)[:, None]
    counter[..., 1] = np.uint32(purpose)
    counter[..., 2] = np.arange(blocks, dtype=np.uint32)[None, :]
    words = philox4x32(counter, key[:, None, :]).astype(np.uint64).reshape(B, blocks * 2, 2)
    bits = ((words[..., 0] >> np.uint64(5)) << np.uint64(26)) | (words[..., 1] >> np.uint64(6))
    return (bits.astype(np.float64) * (1.0 / (1 << 53)))[:, :n]


def _words(value: int, n: int) -> list[int]:
    """A non-negative int as n 32-bit words, least significant first (longer ints folded
    by XOR of their n-word chunks)."""
    words = [0] * n
    i = 0
    while True:
        words[i % n] ^= value & 0xFFFFFFFF
        value >>= 32
        i += 1
        if value == 0 and i >= n:
            return words


def episode_keys(entropy, seed_key, episode) -> np.ndarray:
    """(B, 2) uint32 stream keys of the episodes `episode` of the seed streams
    (`entropy`, `seed_key`) (docs/rules.md: Seeds and episodes), one per env.

    Two Philox blocks: the first counts (episode, seed key) under the entropy's low 64
    bits, the second encrypts that under its high 64 bits (entropy beyond 128 bits is
    folded in), with KEY_SPAWN in the counter, so the key depends on the whole seed and
    on nothing else.
    """
    ent = np.array([_words(int(e), 4) for e in entropy], dtype=np.uint32).reshape(-1, 4)
    ep = np.array([_words(int(e), 2) for e in episode], dtype=np.uint32).reshape(-1, 2)
    sk = np.array([_words(int(k), 1)[0] for k in seed_key], dtype=np.uint32)
    counter = np.stack([ep[:, 0], ep[:, 1], sk, np.full_like(sk, KEY_SPAWN)], -1)
    first = philox4x32(counter, ent[:, :2])
    return philox4x32(first, ent[:, 2:])[:, :2].copy()
