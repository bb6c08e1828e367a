"""``hipad-data validate``: every check on a cache, each finding with a stable rule id.

Rule ids: ``cache.index`` (index unreadable or of an unknown version), ``cache.orphan-file`` (a clip file the index
does not list), ``cache.missing-file``, ``cache.checksum-mismatch``, ``cache.unreadable`` (a clip file Arrow cannot
read, or of an unknown schema version), ``cache.index-mismatch`` (the index row disagrees with the file's header),
``cache.stray-temp`` (a temp file left by a killed writer), and the data-model rules ``clip.*``
(``clip.empty``, ``clip.non-monotonic-time``, ``clip.nan-pose``, ``clip.shape``, ``clip.dtype``, ...).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from hipad_data.cache.clip_file import clip_summary, read_clip
from hipad_data.cache.store import ClipStore, sha256_file
from hipad_data.errors import CacheError


@dataclass(frozen=True, slots=True)
class Finding:
    """One failed check of ``hipad-data validate``: the rule, where (file, record, field) and why."""

    rule: str
    file: str
    record: str
    field: str
    message: str

    def __str__(self) -> str:
        where = ": ".join(p for p in (self.file, f"record {self.record}" if self.record else "",
                                      f"field {self.field}" if self.field else "") if p)
        return f"[{self.rule}] {where}: {self.message}"


def validate_cache(root: str) -> tuple[list[Finding], int]:
    """All findings for the cache at ``root``, and the number of clips checked."""
    findings: list[Finding] = []
    try:
        store = ClipStore(root)
        rows = store.rows()
    except CacheError as e:
        return [Finding("cache.index", e.file, e.record, e.field, e.reason)], 0
    for tmp in store.temp_files():
        findings.append(Finding("cache.stray-temp", str(tmp), "", "", "temp file left by an interrupted write"))
    listed = {store.root / r.file for r in rows.values()}
    for path in store.clip_files():
        if path not in listed:
            findings.append(Finding("cache.orphan-file", str(path), "", "", "clip file not listed in the index"))
    for clip_id, row in sorted(rows.items()):
        path = store.root / row.file
        if not path.exists():
            findings.append(Finding("cache.missing-file", str(path), clip_id, "file", "listed in the index, absent"))
            continue
        digest = sha256_file(path)
        if digest != row.sha256:
            findings.append(Finding("cache.checksum-mismatch", str(path), clip_id, "sha256",
                                    f"file hashes to {digest[:12]}…, the index says {row.sha256[:12]}…"))
        try:
            clip = read_clip(path, validate=False)
        except CacheError as e:
            findings.append(Finding("cache.unreadable", str(path), clip_id, e.field, e.reason))
            continue
        try:
            problems = clip.problems()
        except Exception as e:  # arrays so broken that the checks themselves fail
            findings.append(Finding("clip.shape", str(path), clip_id, "", f"malformed arrays ({e})"))
            continue
        for p in problems:
            findings.append(Finding(p.rule, str(path), clip_id, p.field, p.message))
        if problems:
            continue
        summary = clip_summary(clip)
        stored = {"n_frames": row.n_frames, "n_ego_poses": row.n_ego_poses, "n_agents": row.n_agents,
                  "n_map_elements": row.n_map_elements, "n_cameras": row.n_cameras, "t0_ns": row.t0_ns,
                  "t1_ns": row.t1_ns, "category_counts": json.loads(row.category_counts)}
        for key, value in stored.items():
            if summary[key] != value:
                findings.append(Finding("cache.index-mismatch", str(path), clip_id, key,
                                        f"index says {value}, the file holds {summary[key]}"))
        if clip.clip_id != clip_id:
            findings.append(Finding("cache.index-mismatch", str(path), clip_id, "clip_id",
                                    f"the file holds clip {clip.clip_id!r}"))
    return findings, len(rows)
