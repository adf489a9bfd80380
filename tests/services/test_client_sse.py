"""The client's Server-Sent Events parser follows the WHATWG event-stream rules."""

from __future__ import annotations

from services.client import SseEvent, parse_sse


def _lines(text: str) -> list[str]:
    return text.split("\n")


def test_fields_are_parsed_and_one_leading_space_stripped() -> None:
    events = list(parse_sse(_lines('event: chunk\ndata: {"a": 1}\nid: 7\n\n')))
    assert events == [SseEvent(id="7", event="chunk", data='{"a": 1}')]
    assert events[0].json() == {"a": 1}


def test_multi_line_data_is_joined_with_newlines() -> None:
    (event,) = parse_sse(_lines("data: one\ndata:two\ndata:  three\n\n"))
    assert event.data == "one\ntwo\n three"


def test_comments_and_keepalive_pings_dispatch_nothing() -> None:
    events = list(parse_sse(_lines(": ping\n\n: ping\n\ndata: x\n\n")))
    assert [e.data for e in events] == ["x"]


def test_event_type_defaults_to_message_and_resets_per_event() -> None:
    events = list(parse_sse(_lines("event: status\ndata: a\n\ndata: b\n\n")))
    assert [(e.event, e.data) for e in events] == [("status", "a"), ("message", "b")]


def test_last_id_carries_over_to_later_events() -> None:
    events = list(parse_sse(_lines("id: 3\ndata: a\n\ndata: b\n\n")))
    assert [e.id for e in events] == ["3", "3"]


def test_id_with_nul_is_ignored() -> None:
    (event,) = parse_sse(_lines("id: 1\0\ndata: a\n\n"))
    assert event.id is None


def test_unterminated_last_event_is_not_dispatched() -> None:
    assert list(parse_sse(_lines("data: complete\n\ndata: cut off"))) == [
        SseEvent(id=None, event="message", data="complete")
    ]


def test_field_without_colon_and_unknown_fields_are_harmless() -> None:
    (event,) = parse_sse(_lines("data\nretry: 100\nfoo: bar\ndata: x\n\n"))
    assert event.data == "\nx"
