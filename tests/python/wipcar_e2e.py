"""The E2E checksum of dbc/wipcar.dbc, written independently of the Rust crates for the Python
cross-checks: CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, not reflected, xorout 0xFF) over the
16-bit Data ID (low byte first) and every payload byte after the CHECKSUM byte 0.

The scripts in tests/python import it as a sibling module; tests/vcan-vm/check.py adds this
directory to its path.
"""


def crc8_sae_j1850(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_crc(data_id: int, data: bytes) -> int:
    """The CHECKSUM of a frame with payload `data` (byte 0 is the CHECKSUM, not covered)."""
    return crc8_sae_j1850(bytes([data_id & 0xFF, data_id >> 8]) + bytes(data[1:]))


assert crc8_sae_j1850(b"123456789") == 0x4B  # the catalogue's check value
