"""OUT samples authenticated end to end (shared/out_mac.py): a tag per edge, keys known to
the edge's two ends only."""
import os

import numpy as np

from shared import out_mac, wire


def test_a_tag_verifies_for_its_receiver_only_and_for_the_exact_payload(tmp_path):
    secret = os.urandom(32)
    hears = {1: (0,), 2: (0, 1), 3: (1, 2)}
    assert out_mac.edges(hears) == [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3)]
    doc1 = out_mac.keys_for(secret, hears, [1])
    send1, recv1 = out_mac.load_keys(out_mac.write_keys(tmp_path / "a1.key", doc1))
    assert oct((tmp_path / "a1.key").stat().st_mode & 0o777) == "0o600"
    assert set(send1[1]) == {2, 3} and set(recv1[1]) == {0}
    _, recv2 = out_mac.load_keys(out_mac.write_keys(tmp_path / "a2.key", out_mac.keys_for(secret, hears, [2])))
    _, recv3 = out_mac.load_keys(out_mac.write_keys(tmp_path / "a3.key", out_mac.keys_for(secret, hears, [3])))
    y = np.array([0.25])
    data = wire.encode_out(1, 40, y, y)
    att = out_mac.attach(send1[1], data)
    assert out_mac.verify(att, 2, recv2[2][1], data) and out_mac.verify(att, 3, recv3[3][1], data)
    forged = wire.encode_out(1, 40, y + 1, y)
    assert not out_mac.verify(att, 2, recv2[2][1], forged)                 # another payload
    assert not out_mac.verify(att, 2, recv3[3][1], data)                   # another edge's key
    assert not out_mac.verify(None, 2, recv2[2][1], data) and not out_mac.verify(b"x" * 7, 2, recv2[2][1], data)
    # agent 3 hears agent 1 too, but cannot make agent 1's tag for agent 2 with what it holds
    mine = out_mac.attach({2: recv3[3][1]}, forged)
    assert not out_mac.verify(mine, 2, recv2[2][1], forged)
