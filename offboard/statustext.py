"""STATUSTEXT chunks joined into whole messages (pure).

MAVLink 2 splits a text longer than the 50-character field into chunks with the same non-zero `id` and a
rising `chunk_seq`; the last chunk is the one shorter than 50 characters (a text of exactly 50 * k characters
ends with an empty chunk). `id` 0 is a message of one chunk. A chunk of a new id, or a gap in `chunk_seq`, ends
the text pending before it (so a lost last chunk never swallows what came).
"""
from __future__ import annotations

FIELD_CHARS = 50


class StatusTextJoiner:
    def __init__(self) -> None:
        self._id = 0
        self._next_seq = 0
        self._parts: list[str] = []

    def feed(self, text: str, msg_id: int = 0, chunk_seq: int = 0) -> list[str]:
        """The whole messages this chunk completes (oldest first); `text` without its trailing NULs."""
        done: list[str] = []
        if self._parts and (msg_id != self._id or chunk_seq != self._next_seq):
            done.append(self._flush())
        if msg_id == 0:
            done.append(text)
            return done
        self._id, self._next_seq = msg_id, chunk_seq + 1
        self._parts.append(text)
        if len(text) < FIELD_CHARS:
            done.append(self._flush())
        return done

    def _flush(self) -> str:
        text = "".join(self._parts)
        self._parts, self._id, self._next_seq = [], 0, 0
        return text
