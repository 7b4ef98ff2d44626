"""Samples taken from a DDS reader undecoded, so that each is judged (and a
foreign writer's dropped) before any decoding."""

from __future__ import annotations

from typing import Any


def take_raw(reader: Any, n: int) -> list[tuple[bytes, Any]]:
    """Up to ``n`` samples of ``reader``, undecoded: (CDR bytes, sample info).

    ``DataReader.take`` decodes a whole batch and loses it all when one
    sample fails to decode; taken raw, each is decoded on its own and a
    foreign writer's samples are dropped without decoding.
    """
    from cyclonedds._clayer import ddspy_take
    from cyclonedds.core import DDSException, InstanceState, SampleState, ViewState

    ret = ddspy_take(reader._ref, SampleState.Any | ViewState.Any | InstanceState.Any, n)
    if isinstance(ret, int):
        raise DDSException(ret, "while taking poses")
    return [(data, info) for data, info in ret if info.valid_data]
