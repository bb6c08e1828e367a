"""A seeded, deterministic k-means: k-means++ seeding, Lloyd iterations, empty clusters re-seeded.

The official anchor scripts (nullmax-vision/HiP-AD ``tools/kmeans/*.py``) call scikit-learn's ``KMeans(n_clusters=K)``
with its defaults and no seed: greedy k-means++ seeding (``2 + int(ln K)`` candidates per centre, the one that lowers
the potential most is kept), Lloyd iterations until the squared centre shift is at most ``tol`` times the mean
per-feature variance (tol 1e-4) or 300 iterations, an empty cluster moved to the point farthest from its centre.
This module does the same, seeded from ``np.random.default_rng(seed)``, with every reduction a plain loop (scipy's
``cdist``, ``np.bincount``; no BLAS matrix product), so that the result does not depend on the number of threads.
Fewer samples than clusters: the samples are repeated with a small deterministic jitter (a warning is returned; the
official script would fail).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.distance import cdist

F64 = NDArray[np.float64]
#: Rows per block of the point-to-centre distance computation (bounds memory at rows x k x d float64).
_BLOCK_ROWS = 2048
#: Relative scale of the jitter added to repeated samples when there are fewer samples than clusters.
JITTER_SCALE = 1e-3


@dataclass(frozen=True)
class KMeansResult:
    """``centers`` (k, d) in the samples' units, ``labels`` (n,) the centre of each sample, ``inertia`` the sum of
    squared distances to the assigned centres, ``iterations`` Lloyd iterations run, ``warnings`` messages (e.g.
    fewer samples than clusters)."""

    centers: F64
    labels: NDArray[np.int64]
    inertia: float
    iterations: int
    warnings: tuple[str, ...] = field(default=())


def squared_distances(x: F64, centers: F64) -> F64:
    """(n, k) squared Euclidean distances of ``x`` (n, d) to ``centers`` (k, d): scipy's ``cdist``
    ``sqeuclidean`` (a plain C loop summing squared differences, no BLAS matrix product, so thread-count
    independent; ``scipy.cluster.vq.vq`` is not used because it switches to ``dgemm`` above 5 features)."""
    return np.asarray(cdist(x, centers, "sqeuclidean"), np.float64)


def _assign(x: F64, centers: F64) -> tuple[NDArray[np.int64], F64]:
    """Nearest centre (lowest index on ties) and its squared distance, by blocks of rows."""
    labels = np.empty(len(x), np.int64)
    dist = np.empty(len(x))
    for a in range(0, len(x), _BLOCK_ROWS):
        d = squared_distances(x[a:a + _BLOCK_ROWS], centers)
        lab = d.argmin(axis=1)
        labels[a:a + _BLOCK_ROWS] = lab
        dist[a:a + _BLOCK_ROWS] = d[np.arange(len(d)), lab]
    return labels, dist


def kmeans_plusplus(x: F64, k: int, rng: np.random.Generator) -> F64:
    """(k, d) greedy k-means++ seeds of ``x`` (n, d), n >= k: the first centre uniform, each next one the best of
    ``2 + int(ln k)`` candidates drawn with probability proportional to the squared distance to the nearest centre
    so far (scikit-learn's rule); duplicates of chosen points are drawn uniformly once every distance is 0."""
    n = len(x)
    trials = 2 + int(math.log(k))
    centers = np.empty((k, x.shape[1]))
    first = int(rng.integers(n))
    centers[0] = x[first]
    closest = squared_distances(x, centers[:1])[:, 0]
    for c in range(1, k):
        potential = float(closest.sum())
        if potential <= 0.0:
            cand = rng.integers(n, size=trials)
        else:
            cum = np.cumsum(closest)
            cand = np.minimum(np.searchsorted(cum, rng.random(trials) * cum[-1], side="right"), n - 1)
        cand_d = np.minimum(closest[None, :], squared_distances(x, x[cand]).T)
        best = int(cand_d.sum(axis=1).argmin())
        centers[c] = x[cand[best]]
        closest = cand_d[best]
    return centers


def _reseed_empty(x: F64, centers: F64, labels: NDArray[np.int64], dist: F64, counts: NDArray[np.int64]) -> None:
    """Move every empty cluster (in index order) to the sample farthest from its centre (ties: lowest index) and
    reassign that sample (scikit-learn's relocation rule), in place."""
    empty = np.flatnonzero(counts == 0)
    if not empty.size:
        return
    order = np.argsort(-dist, kind="stable")
    taken = 0
    for c in empty:
        while counts[labels[order[taken]]] <= 1 and taken < len(order) - 1:
            taken += 1  # never empty another cluster to fill this one
        i = int(order[taken])
        taken += 1
        counts[labels[i]] -= 1
        labels[i] = c
        counts[c] = 1
        dist[i] = 0.0
        centers[c] = x[i]


def _means(x: F64, labels: NDArray[np.int64], k: int) -> tuple[F64, NDArray[np.int64]]:
    """Per-cluster means (k, d) (0 for an empty cluster) and counts (k,), by ``np.bincount`` (sequential sums)."""
    counts = np.bincount(labels, minlength=k).astype(np.int64)
    sums = np.stack([np.bincount(labels, weights=x[:, j], minlength=k) for j in range(x.shape[1])], axis=1)
    return sums / np.maximum(counts, 1)[:, None], counts


def kmeans(x: NDArray[np.floating], k: int, seed: int | tuple[int, ...] = 0, max_iter: int = 300,
           tol: float = 1e-4) -> KMeansResult:
    """Cluster ``x`` (n, d) (any units; float64 internally) into ``k`` centres.

    Seeds: :func:`kmeans_plusplus` with ``np.random.default_rng(seed)``. Lloyd iterations stop when the labels no
    longer change, when the squared centre shift is at most ``tol * mean(var(x, axis=0))`` (scikit-learn's
    tolerance) or after ``max_iter``. An empty cluster is re-seeded at the farthest sample. ``n < k``: the samples
    are repeated (row ``i`` of the centres is sample ``i % n``) and every repetition shifted by a normal jitter of
    ``JITTER_SCALE`` times the data's scale (1 if the data has none), with a warning. ``n == 0`` is a
    ``ValueError``. The same inputs and seed give the same result bit for bit, whatever the thread count."""
    data = np.asarray(x, np.float64)
    if data.ndim != 2:
        raise ValueError(f"kmeans needs (n, d) samples, got shape {data.shape}")
    n = len(data)
    if k < 1:
        raise ValueError(f"kmeans needs k >= 1, got {k}")
    if n == 0:
        raise ValueError("kmeans needs at least one sample")
    rng = np.random.default_rng(seed)
    if n < k:
        scale = float(np.abs(data).max()) or 1.0
        idx = np.arange(k) % n
        centers = data[idx].copy()
        repeat = np.arange(k) >= n
        centers[repeat] += rng.normal(0.0, JITTER_SCALE * scale, size=(int(repeat.sum()), data.shape[1]))
        labels, dist = _assign(data, centers)
        return KMeansResult(centers, labels, float(dist.sum()), 0,
                            (f"{n} samples for {k} clusters: samples repeated with a {JITTER_SCALE:g} x scale "
                             "jitter",))
    threshold = tol * float(np.var(data, axis=0).mean())
    centers = kmeans_plusplus(data, k, rng)
    labels, dist = _assign(data, centers)
    iterations = 0
    for iterations in range(1, max_iter + 1):  # noqa: B007 - the count is reported
        new, counts = _means(data, labels, k)
        new[counts == 0] = centers[counts == 0]
        _reseed_empty(data, new, labels, dist, counts)
        shift = float(((new - centers) ** 2).sum())
        centers = new
        new_labels, dist = _assign(data, centers)
        unchanged = bool(np.array_equal(new_labels, labels))
        labels = new_labels
        if unchanged or shift <= threshold:
            break
    return KMeansResult(centers, labels, float(dist.sum()), iterations)
