"""The newest of one publisher's samples when two readers deliver them (the drive state's latched
reader and its best-effort one): each sample carries the publisher's sequence number; a sample
is taken once, and never after a newer one from the same sender."""
from __future__ import annotations


class NewestBySequence:
    def __init__(self):
        self._last: dict[bytes, int] = {}          # sender (GID) -> the newest sequence taken

    def take(self, sender: bytes, sequence: str) -> bool:
        """Is this sample new?  sequence: the sample's own (decimal text); one without a
        sequence is new (taken as it comes).  0 always is: a publisher's first (also one
        restarted where no GIDs tell two senders apart)."""
        if not sequence.isdigit():
            return True
        n = int(sequence)
        if 0 < n <= self._last.get(sender, -1):
            return False                            # the other reader's copy, or older than one taken
        self._last[sender] = n
        return True
