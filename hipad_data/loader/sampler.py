"""``TemporalBatchSampler``: batches whose slot b walks one sequence after another in time order, so that a
model can carry its instance bank from batch to batch (SparseDrive / HiP-AD ``GroupInBatchSampler``), as a
``batch_sampler`` of ``torch.utils.data.DataLoader`` (needs torch).

Per epoch the dataset's sequences are shuffled (``seed + epoch``) and dealt to the ``batch_size x num_replicas``
slots, each to the slot with the fewest samples so far; slot streams are the concatenations of their sequences.
An epoch has as many batches as the longest stream; a slot that runs out starts again from its first sequence,
always at a sequence start, so every slot's consecutive samples are consecutive in one sequence or begin a new
one (``is_first``). Each item is ``(dataset index, epoch)``.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

try:
    from torch.utils.data import Sampler
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError("hipad_data.loader.sampler needs torch: pip install 'hipad-data[model]'") from e


class TemporalBatchSampler(Sampler[list[tuple[int, int]]]):
    """Temporal batches over ``dataset.sequences`` (lists of dataset indices in time order).

    dataset: has ``sequences`` (a :class:`~hipad_data.loader.dataset.ClipDataset`). batch_size: slots per batch
    on this replica. seed: shuffle seed. shuffle: shuffle the sequences each epoch (else cache order).
    num_replicas, rank: distributed training; this replica gets slots ``rank * batch_size ...``.
    """

    def __init__(self, dataset: Any, batch_size: int, seed: int = 0, *, shuffle: bool = True, num_replicas: int = 1,
                 rank: int = 0) -> None:
        """Check the arguments; the streams are dealt in ``__iter__``."""
        if batch_size < 1 or num_replicas < 1 or not 0 <= rank < num_replicas:
            raise ValueError(f"need batch_size >= 1 and 0 <= rank < num_replicas, got {batch_size}, {rank}, "
                             f"{num_replicas}")
        self.sequences: Sequence[NDArray[np.int64]] = [s for s in dataset.sequences if len(s)]
        if not self.sequences:
            raise ValueError("the dataset has no sequences")
        self.batch_size, self.seed, self.shuffle = batch_size, seed, shuffle
        self.num_replicas, self.rank = num_replicas, rank
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Shuffle (and augment) for ``epoch``."""
        self.epoch = int(epoch)

    def streams(self) -> list[list[NDArray[np.int64]]]:
        """The sequences of every slot of every replica this epoch (``batch_size * num_replicas`` lists)."""
        order = np.arange(len(self.sequences))
        if self.shuffle:
            order = np.random.default_rng([self.seed & 0xFFFFFFFF, self.epoch]).permutation(order)
        n_slots = self.batch_size * self.num_replicas
        slots: list[list[NDArray[np.int64]]] = [[] for _ in range(n_slots)]
        heap = [(0, s) for s in range(n_slots)]
        for i in order:
            total, s = heapq.heappop(heap)
            slots[s].append(self.sequences[int(i)])
            heapq.heappush(heap, (total + len(self.sequences[int(i)]), s))
        # A slot dealt nothing (fewer sequences than slots) borrows sequences in epoch order.
        for s, seqs in enumerate(slots):
            if not seqs:
                seqs.append(self.sequences[int(order[s % len(order)])])
        return slots

    def _n_batches(self, slots: list[list[NDArray[np.int64]]]) -> int:
        return max(sum(len(q) for q in seqs) for seqs in slots)

    def __len__(self) -> int:
        return self._n_batches(self.streams())

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        slots = self.streams()
        n = self._n_batches(slots)
        mine = slots[self.rank * self.batch_size:(self.rank + 1) * self.batch_size]
        streams = []
        for seqs in mine:
            flat = np.concatenate(seqs)
            reps = -(-n // len(flat))
            streams.append(np.tile(flat, reps)[:n])  # refills start at the slot's first sequence's start
        for b in range(n):
            yield [(int(s[b]), self.epoch) for s in streams]
