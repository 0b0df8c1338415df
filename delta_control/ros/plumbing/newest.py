"""The newest of one publisher's samples when two readers deliver them (the drive state's latched
reader and its best-effort one): each sample carries the publisher's sequence number; a sample
is taken once, and never after a newer one from the same sender."""
from __future__ import annotations


class NewestBySequence:
    def __init__(self):
        self._last: dict = {}                       # sender -> the newest sequence taken

    def take(self, sender, sequence: str) -> bool:
        """Is this sample new?  sender: what tells two publishers apart (hashable: a GID, with
        more where GIDs may be missing); sequence: the sample's own (decimal text).  One without
        a sequence is new (taken as it comes)."""
        if not sequence.isdigit():
            return True
        n = int(sequence)
        if n <= self._last.get(sender, -1):
            return False                            # the other reader's copy, or older than one taken
        self._last[sender] = n
        return True
