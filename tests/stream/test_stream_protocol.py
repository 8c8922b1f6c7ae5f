"""The frame header codec and the published protocol description."""

from __future__ import annotations

import httpx2
import numpy as np
import pytest

from server.api.schemas_streams import ErrorCode, StreamError, decode_header, encode_frame, with_queue_ms


def test_the_header_round_trips_with_and_without_a_pose() -> None:
    pose = np.eye(4)
    pose[:3, 3] = (1.5, -2.0, 30.25)
    data = encode_frame(7, 0.25, b"\xff\xd8jpeg", pose)
    header = decode_header(data)
    assert (header.frame, header.timestamp, header.size) == (7, 0.25, 148)
    np.testing.assert_array_equal(header.pose, pose)
    assert data[header.size:] == b"\xff\xd8jpeg"
    plain = decode_header(encode_frame(2**32 - 1, 0.0, b"png"))
    assert plain.pose is None and plain.frame == 2**32 - 1 and plain.size == 20


@pytest.mark.parametrize(("data", "says"), [
    (b"P3DF", "shorter than the 20-byte frame header"),
    (b"XXXX" + encode_frame(1, 0.0, b"")[4:], "field 'magic'"),
    (encode_frame(1, 0.0, b"")[:4] + b"\x02" + encode_frame(1, 0.0, b"")[5:], "field 'version'"),
    (encode_frame(1, 0.0, b"", np.eye(4))[:60], "pose bytes are missing"),
    (encode_frame(1, 0.0, b"", np.full((4, 4), 2.0)), "field 'pose'"),
])
def test_bad_headers_say_what_is_wrong(data: bytes, says: str) -> None:
    with pytest.raises(StreamError) as caught:
        decode_header(data)
    assert caught.value.code == ErrorCode.BAD_HEADER and says in caught.value.reason and not caught.value.fatal


def test_queue_ms_is_appended_to_the_tracks_json() -> None:
    assert with_queue_ms(b'{"type":"tracks","processing_ms":1.5}', 0.25) == \
        b'{"type":"tracks","processing_ms":1.5,"queue_ms":0.250}'


def test_the_protocol_is_published(service) -> None:
    spec = httpx2.get(service.url.replace("ws://", "http://") + "/openapi.json").json()
    assert "WebSocket" in spec["paths"]["/v1/streams/protocol"]["get"]["description"]
    protocol = httpx2.get(service.url.replace("ws://", "http://") + "/v1/streams/protocol").json()
    assert protocol["frame_header"]["size"] == 20
    assert set(protocol["messages"]) == {"start", "frame", "end", "started", "tracks", "dropped", "ended", "error"}
    assert "bad_header" in protocol["messages"]["error"]["$defs"]["ErrorCode"]["enum"]
