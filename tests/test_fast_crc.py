"""pymavlink computes MAVLink's CRC-16/MCRF4XX with `fastcrc` when it is importable.

`fastcrc` is a declared dependency because the pure-Python CRC loop is about half of
pymavlink's CPU per message (encode + decode of one GLOBAL_POSITION_INT: ~52 us -> ~24 us on
the 2-core CI machine under load). This test fails if the dependency goes missing or
pymavlink stops picking it up, and checks that both CRCs agree on MAVLink's own check value.
"""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.generator import mavcrc


def test_pymavlink_uses_the_compiled_crc() -> None:
    assert mavcrc.mcrf4xx is not None
    assert mavlink2.x25crc is mavlink2._x25crc_fast


@given(st.binary(max_size=300))
def test_fast_and_slow_crc_agree(data: bytes) -> None:
    assert mavcrc.x25crc_fast(data).crc == mavcrc.x25crc_slow(data).crc


def test_crc_check_value() -> None:
    # CRC-16/MCRF4XX of b"123456789" is 0x6F91 (the catalogue's check value)
    assert mavcrc.x25crc_fast(b"123456789").crc == 0x6F91
