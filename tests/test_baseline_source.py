"""``hipad-data baseline --source``: only the clips of one source are predicted and written."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from cli_checks import assert_nothing_written, assert_one_error_line, files_under
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.cli.data_app import app
from hipad_data.testing.clips import make_clip

runner = CliRunner()


@pytest.fixture
def two_sources(tmp_path: Path) -> tuple[Path, dict[str, list[str]]]:
    """A cache of three synthetic clips: two of source ``synthetic`` and one relabelled ``other``; and each
    source's keyframe tokens."""
    clips = [make_clip(0), make_clip(1, clip_id="other-0001")]
    clips[1] = dataclasses.replace(clips[1], provenance=dataclasses.replace(clips[1].provenance, source="other"))
    clips.append(make_clip(2))
    store = ClipStore(tmp_path / "cache", create=True)
    store.commit([store.write_clip(c, f"clip {i}") for i, c in enumerate(clips)])
    tokens: dict[str, list[str]] = {}
    for c in clips:
        tokens.setdefault(c.provenance.source, []).extend(str(t) for t in c.keyframes.token)
    assert len(tokens["other"]) == 8 and len(tokens["synthetic"]) == 16
    assert not set(tokens["other"]) & set(tokens["synthetic"])
    return tmp_path / "cache", tokens


@pytest.mark.parametrize("kind", ["gt-noise", "constant-velocity"])
def test_source_writes_only_its_clips(two_sources: tuple[Path, dict[str, list[str]]], tmp_path: Path,
                                      kind: str) -> None:
    cache, tokens = two_sources
    for source in ("other", "synthetic", None):
        out = tmp_path / f"{kind}-{source}.json"
        r = runner.invoke(app, ["baseline", "--kind", kind, "--cache", str(cache), "--out", str(out),
                                *(["--source", source] if source else [])])
        assert r.exit_code == 0, r.output
        want = tokens[source] if source else [t for s in sorted(tokens) for t in tokens[s]]
        results = json.loads(out.read_text())["results"]
        assert sorted(results) == sorted(want), source
        assert f"for {len(want)} keyframes" in r.output
        if kind == "gt-noise":
            assert {b["sample_token"] for v in results.values() for b in v["boxes"]} <= set(want)


def test_unknown_source_is_one_line_and_writes_nothing(two_sources: tuple[Path, dict[str, list[str]]],
                                                       tmp_path: Path) -> None:
    cache, _ = two_sources
    out = tmp_path / "p.json"
    before = files_under(tmp_path)
    r = runner.invoke(app, ["baseline", "--kind", "stationary", "--cache", str(cache), "--out", str(out), "--source",
                            "nuscenes"])
    assert_one_error_line(r, "no clip of source 'nuscenes'", "other, synthetic", file=cache, field="--source")
    assert_nothing_written(before, tmp_path)
