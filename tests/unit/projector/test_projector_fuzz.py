"""Fuzzing the decoder (hypothesis): random and mutated input never raises anything but
ProjectorProtocolError, and every valid frame embedded in garbage is recovered.

``test_fuzz_batches`` feeds 100,000 inputs (2,000 hypothesis examples x 50 inputs derived
from the example's random stream: random bytes, mutated frames, valid frames in garbage),
which fits the CI budget; the plain properties below run 400 examples each for good
shrinking. PROJECTOR_FUZZ_EXAMPLES scales the batch count (bench: 20000 -> 1,000,000 inputs).
"""

from __future__ import annotations

import os
import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_interface.projector import codec
from firmware_interface.projector.codec import Decoder, ProjectorProtocolError, encode

BATCHES = int(os.environ.get("PROJECTOR_FUZZ_EXAMPLES", "2000"))
PER_BATCH = 50  # inputs per hypothesis example: BATCHES * PER_BATCH = 100,000 by default
_HC = [HealthCheck.too_slow, HealthCheck.data_too_large]
FAST = settings(max_examples=400, deadline=None, database=None, suppress_health_check=_HC)
BATCH = settings(max_examples=BATCHES, deadline=None, database=None, suppress_health_check=_HC)

pct = st.integers(0, 1000).map(lambda x: x / 10)
u8, u16, u32 = st.integers(0, 255), st.integers(0, 0xFFFF), st.integers(0, 2**32 - 1)
messages = st.one_of(
    st.builds(codec.Hello, st.just(1), st.integers(1, 255), st.integers(100, 0xFFFF)),
    st.builds(codec.SetOutput, st.booleans(), pct, u8),
    st.just(codec.GetStatus()),
    st.just(codec.Keepalive()),
    st.builds(codec.Trigger, u32, u32, u16),
    st.builds(codec.Ack, u8),
    st.builds(codec.Nack, u8, u8, u16),
    st.builds(codec.Version, u8, u8, u8, u8, u8, u16),
    st.builds(
        codec.Status,
        st.booleans(),
        pct,
        pct,
        u8,
        st.integers(-32768, 32767).map(lambda x: x / 100),
        u16.map(lambda x: x / 1000),
        u16.map(lambda x: x / 1000),
        u16,
        u32.map(lambda x: x / 1000),
        u16,
        u16,
    ),
    st.builds(codec.RxError, u16),
)


def _feed_chunked(data: bytes, rnd: random.Random, flush: bool = False) -> list[codec.Frame]:
    dec = Decoder()
    frames: list[codec.Frame] = []
    i = 0
    while i < len(data):
        n = rnd.randint(1, 40)
        frames += dec.feed(data[i : i + n])
        i += n
    if flush:
        frames += dec.flush()
    return frames


def _garbage(rnd: random.Random, wires: list[bytes]) -> bytes:
    """Random bytes, sometimes with 0x00 runs or fragments of real frames."""
    out = bytearray(rnd.randbytes(rnd.randint(0, 80)))
    if rnd.random() < 0.3:
        w = rnd.choice(wires)
        a = rnd.randrange(len(w))
        out[rnd.randint(0, len(out)) :] = w[a : rnd.randint(a, len(w))]
    if rnd.random() < 0.2:
        out[rnd.randint(0, len(out)) :] = b"\x00" * rnd.randint(1, 3)
    return bytes(out)


def _mutate(rnd: random.Random, wire: bytes) -> bytes:
    b = bytearray(wire)
    for _ in range(rnd.randint(1, 4)):
        op, pos = rnd.random(), rnd.randrange(len(b) + 1)
        if op < 0.4 and pos < len(b):
            b[pos] ^= rnd.randint(1, 255)  # corrupt
        elif op < 0.7 and pos < len(b):
            del b[pos]  # drop
        elif op < 0.9:
            b.insert(pos, rnd.randint(0, 255))  # insert
        else:
            b[pos:pos] = b[max(0, pos - 5) : pos]  # duplicate a run
    return bytes(b)


@BATCH
@given(seed=u32, msgs=st.lists(messages, min_size=1, max_size=4))
def test_fuzz_batches(seed: int, msgs: list[codec.Message]) -> None:
    rnd = random.Random(seed)  # hypothesis picks the seed (st.randoms() is 50x slower)
    wires = [encode(m, rnd.randrange(0x10000)) for m in msgs]
    for k in range(PER_BATCH):
        kind = k % 3
        if kind == 0:  # random bytes: only the decoder's own error may escape (none does)
            data = _garbage(rnd, wires)
        elif kind == 1:  # mutated frames back to back
            data = b"".join(_mutate(rnd, w) if rnd.random() < 0.7 else w for w in wires)
        else:  # intact frames embedded in garbage
            i = rnd.randrange(len(wires))
            data = _garbage(rnd, wires) + wires[i] + _garbage(rnd, wires)
        try:
            frames = _feed_chunked(data, rnd, flush=rnd.random() < 0.5)
        except ProjectorProtocolError:
            frames = []
            assert kind != 2, "feed() raised on bytes"
        if kind == 2:
            seq = int.from_bytes(codec.cobs_decode(wires[i][1:-1])[2:4], "little")
            assert codec.Frame(seq, msgs[i]) in frames


@FAST
@given(data=st.binary(max_size=200), cuts=st.lists(st.integers(0, 200), max_size=4))
def test_random_bytes_never_escape(data: bytes, cuts: list[int]) -> None:
    dec = Decoder()
    last = 0
    for c in [*sorted({min(c, len(data)) for c in cuts}), len(data)]:
        for f in dec.feed(data[last:c]):  # a chance-valid frame is still a well-formed one
            assert isinstance(f.msg, codec.Message) and 0 <= f.seq <= 0xFFFF
        last = c
    dec.flush()


@FAST
@given(msg=messages, seq=u16, before=st.binary(max_size=40), after=st.binary(max_size=40))
def test_frame_in_garbage_is_recovered(
    msg: codec.Message, seq: int, before: bytes, after: bytes
) -> None:
    assert codec.Frame(seq, msg) in Decoder().feed(before + encode(msg, seq) + after)


@FAST
@given(msg=messages, seq=u16, pos=st.integers(0, 80), mask=st.integers(1, 255))
def test_one_corrupted_byte_is_never_accepted(
    msg: codec.Message, seq: int, pos: int, mask: int
) -> None:
    wire = bytearray(encode(msg, seq))
    wire[pos % len(wire)] ^= mask
    dec = Decoder()
    frames = dec.feed(bytes(wire)) + dec.flush()
    # a burst of <= 16 bits never passes CRC-16; a new 0x00 only splits the frame
    assert codec.Frame(seq, msg) not in frames
    assert all(f.msg.TYPE == msg.TYPE and f.seq == seq for f in frames) or not frames
