import json
import time

import pytest

from hr.report.store import ArtifactMissing, Store, verify


def _builder(calls, content="x"):
    def build(folder):
        calls.append(folder)
        (folder / "payload.txt").write_text(content)
        return {"note": "built"}

    return build


def test_same_parameters_load_without_building(tmp_path):
    store, calls = Store(tmp_path), []
    a = store.get("stage", "thing", {"n": 1}, _builder(calls), seed=3)
    b = store.get("stage", "thing", {"n": 1}, _builder(calls), seed=3)
    assert len(calls) == 1 and a.key == b.key and a.path == b.path
    m = a.manifest
    assert m["params"] == {"n": 1} and m["seed"] == 3 and m["note"] == "built"
    assert set(m) >= {"versions", "git_revision", "wall_time_s", "files", "upstream", "created"}
    assert m["files"]["payload.txt"]["bytes"] == 1
    assert m["peak_rss_mb"] > 10 and 0 <= m["peak_rss_raised_mb"] <= m["peak_rss_mb"]  # the builder's memory, read back


def test_a_build_that_allocates_raises_its_recorded_peak(tmp_path):
    import resource

    import numpy as np

    before_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    def build(folder):  # more than the process's peak so far, touched: the peak must rise by at least 200 MB
        block = np.ones(int((before_mb + 200) * 2**20) // 8)
        (folder / "x.txt").write_text(str(block.sum()))

    m = Store(tmp_path).get("stage", "big", {"n": 1}, build).manifest
    assert m["peak_rss_raised_mb"] >= 190 and m["peak_rss_mb"] >= before_mb + 190


def test_changed_parameter_rebuilds_only_what_depends_on_it(tmp_path):
    store, calls = Store(tmp_path), []
    up1 = store.get("up", "u", {"n": 1}, _builder(calls))
    other = store.get("up", "other", {"n": 7}, _builder(calls))
    down1 = store.get("down", "d", {"m": 1}, _builder(calls), upstream={"u": up1})
    assert len(calls) == 3
    up2 = store.get("up", "u", {"n": 2}, _builder(calls))
    down2 = store.get("down", "d", {"m": 1}, _builder(calls), upstream={"u": up2})
    assert len(calls) == 5 and up2.key != up1.key and down2.key != down1.key
    # the untouched artifacts are still there and load without building
    store.get("up", "other", {"n": 7}, _builder(calls))
    store.get("down", "d", {"m": 1}, _builder(calls), upstream={"u": up1})
    assert len(calls) == 5 and other.path.exists()


@pytest.mark.parametrize("damage", ["corrupt", "truncate", "delete_manifest", "delete_file"])
def test_damaged_artifact_is_detected_and_rebuilt(tmp_path, damage):
    store, calls = Store(tmp_path), []
    a = store.get("stage", "thing", {"n": 1}, _builder(calls, "hello world"))
    target = a.file("payload.txt")
    if damage == "corrupt":
        target.write_text("hello wXrld")
    elif damage == "truncate":
        target.write_text("hello")
    elif damage == "delete_manifest":
        a.file("manifest.json").unlink()
    else:
        target.unlink()
    assert verify(a.path) is not None
    b = store.get("stage", "thing", {"n": 1}, _builder(calls, "hello world"))
    assert len(calls) == 2 and verify(b.path) is None
    assert b.file("payload.txt").read_text() == "hello world"


def test_failed_build_leaves_nothing_that_loads(tmp_path):
    store = Store(tmp_path)

    def boom(folder):
        (folder / "half.bin").write_bytes(b"\0" * 10)
        raise RuntimeError("killed half way")

    with pytest.raises(RuntimeError):
        store.get("stage", "thing", {"n": 1}, boom)
    assert [p for p in (tmp_path / "stage").iterdir()] == []
    calls = []
    store.get("stage", "thing", {"n": 1}, _builder(calls))
    assert len(calls) == 1


def test_leftover_temporary_folder_of_a_killed_run_is_ignored(tmp_path):
    store, calls = Store(tmp_path), []
    a = store.get("stage", "thing", {"n": 1}, _builder(calls))
    # simulate a SIGKILL during a rebuild: a temporary folder without manifest next to the artifact
    tmp = a.path.parent / f".tmp-{a.path.name}-999-deadbeef"
    tmp.mkdir()
    (tmp / "payload.txt").write_text("partial")
    b = store.get("stage", "thing", {"n": 1}, _builder(calls))
    assert len(calls) == 1 and b.file("payload.txt").read_text() == "x"


def test_force_since_rebuilds_older_artifacts_once(tmp_path):
    calls = []
    Store(tmp_path).get("stage", "thing", {"n": 1}, _builder(calls))
    forced = Store(tmp_path, force_since=time.time() + 1e-3)
    time.sleep(0.01)
    forced.get("stage", "thing", {"n": 1}, _builder(calls))
    forced.get("stage", "thing", {"n": 1}, _builder(calls))  # built during this run: reused
    assert len(calls) == 2


def test_cache_only_refuses_to_build(tmp_path):
    with pytest.raises(ArtifactMissing, match="stage/thing: not in the cache"):
        Store(tmp_path, cache_only=True).get("stage", "thing", {"n": 1}, _builder([]))


def test_keys_do_not_depend_on_dict_order(tmp_path):
    store, calls = Store(tmp_path), []
    a = store.get("s", "t", {"a": 1, "b": [1, 2]}, _builder(calls))
    b = store.get("s", "t", {"b": [1, 2], "a": 1}, _builder(calls))
    assert a.key == b.key and len(calls) == 1
    assert json.loads(a.file("manifest.json").read_text())["key"] == a.key
