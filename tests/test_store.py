"""Store reading, windows, the decoded cache and the window buffer, against the source trials."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from surgeme.errors import SurgemeError
from surgeme.files import is_temporary
from surgeme.ingest.jigsaws import read_kinematics
from surgeme.store import (
    N_FIELDS,
    WindowSampler,
    make_buffer,
    make_windows,
    open_cache,
    open_store,
    to_device,
    window_frames,
)
from surgeme.store.cache import entry_key
from surgeme.store.format import FLOW_SCALE
from surgeme.store.frame_pack import FramePack
from surgeme.store.mcap_reader import read_flow


def test_open_store_tables(tiny_store):
    store = open_store(tiny_store)
    assert store.tasks() == ["Knot_Tying", "Suturing"]
    assert len(store.trials) == 12
    trial = store.trials.index[0]
    assert store.kinematics(trial).shape == (store.trials.loc[trial, "n_frames"], 76)


def test_segment_windows_are_the_first_50_frames_of_long_segments(tiny_store):
    store = open_store(tiny_store)
    windows = make_windows(store, "segment", ["Suturing"])
    segments = store.segments[(store.segments["task"] == "Suturing") & (store.segments["n_frames"] >= 50)]
    assert len(windows) == len(segments) > 0
    got = sorted(zip(windows["trial"], windows["start_frame"], windows["gesture"], strict=True))
    want = sorted(zip(segments["trial"], segments["start_frame"], segments["gesture"], strict=True))
    assert got == want
    assert list(window_frames(10)) == list(range(10, 59, 2))


def test_sliding_windows_stay_inside_their_trial_and_take_the_centre_label(tiny_store):
    store = open_store(tiny_store)
    windows = make_windows(store, "sliding", ["Suturing"], hop=1)
    for trial, group in windows.groupby("trial"):
        n_frames = int(store.trials.loc[trial, "n_frames"])
        assert group["start_frame"].tolist() == list(range(n_frames - 49))
        assert (group["start_frame"] + 48 <= n_frames - 2).all()  # the last flow field is frame n - 2
        segments = store.segments[store.segments["trial"] == trial]
        for start, gesture in zip(group["start_frame"][::7], group["gesture"][::7], strict=True):
            centre = start + 24
            inside = segments[(segments["start_frame"] <= centre) & (segments["end_frame"] >= centre)]
            assert gesture == (inside["gesture"].iloc[0] if len(inside) else "")
    assert (make_windows(store, "sliding", ["Suturing"], hop=5)["start_frame"] % 5 == 0).all()


def test_windows_centred_outside_every_segment_are_kept_unlabelled(tiny_store):
    store = open_store(tiny_store)
    removed = store.segments.iloc[3]
    store.segments = store.segments.drop(store.segments.index[3])  # its frames now lie in no segment
    windows = make_windows(store, "sliding", hop=1)
    centre = windows["start_frame"] + 24
    inside = (
        (windows["trial"] == removed["trial"])
        & (centre >= removed["start_frame"])
        & (centre <= removed["end_frame"])
    )
    assert inside.sum() == removed["n_frames"] and (windows.loc[inside, "gesture"] == "").all()


def test_buffer_fields_come_from_the_same_frames_as_the_source(tiny_store, tiny_tree):
    store = open_store(tiny_store)
    windows = make_windows(store, "sliding", ["Suturing"], hop=1)
    last = windows.groupby("trial").tail(1).index[:2].tolist()  # windows ending at the trial's end
    picked = windows.loc[[0, 37, *last]]
    cache = open_cache(store, ["Suturing"], progress=False)
    assert cache.frame_size == (160, 120)  # (width, height), as sizes users see are
    batch = make_buffer(cache, picked, batch_size=4, shuffle=False).sample()
    assert batch["flow"].shape == (4, N_FIELDS, 2, 120, 160) and batch["flow"].dtype == torch.int16
    assert batch["kinematics"].shape == (4, N_FIELDS, 76)
    flow = to_device(batch, "cpu")["flow"]
    for i, row in enumerate(picked.itertuples()):
        text = read_kinematics(tiny_tree / "Suturing" / "kinematics" / "AllGestures" / f"{row.trial}.txt")
        frames = window_frames(row.start_frame)
        np.testing.assert_array_equal(batch["kinematics"][i].numpy(), text[frames].astype(np.float32))
        for j in (0, 11, N_FIELDS - 1):
            np.testing.assert_array_equal(
                flow[i, j].numpy(), read_flow(store.path(row.trial), int(frames[j]))
            )


def test_both_cameras_stack_left_then_right_flow(stereo_store, tiny_store):
    store = open_store(stereo_store)
    windows = make_windows(store, "sliding", hop=40)
    batch = make_buffer(
        open_cache(store, cameras=("left", "right"), progress=False), windows, batch_size=2
    ).sample()
    assert batch["flow"].shape == (2, N_FIELDS, 4, 120, 160)
    flow = to_device(batch, "cpu")["flow"]
    for i, window in enumerate(batch["window"].tolist()):
        row = windows.iloc[window]
        frame = int(window_frames(row.start_frame)[5])
        for channel, camera in ((0, "left"), (2, "right")):
            source = read_flow(store.path(row.trial), frame, camera)
            np.testing.assert_array_equal(flow[i, 5, channel : channel + 2].numpy(), source)
    with pytest.raises(SurgemeError, match="no left/right flow"):
        open_cache(open_store(tiny_store), cameras=("left", "right"))


def _entries(copy) -> dict[str, float]:
    return {p.name: p.stat().st_mtime_ns for p in (copy / ".cache").iterdir() if not p.name.startswith(".")}


def test_cache_entries_are_shared_by_selections_and_rebuilt_only_for_a_changed_trial(tiny_store, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy, ignore=shutil.ignore_patterns(".cache"))
    store = open_store(copy)
    everything = open_cache(store, progress=False)
    built = _entries(copy)
    assert len(built) == len(store.trials)
    knots = open_cache(open_store(copy), ["Knot_Tying"], progress=False)
    assert _entries(copy) == built  # a selection reads the entries of the run on all tasks
    assert {f.name for f in knots.folders} < set(built)
    store_bytes = sum(p.stat().st_size for p in copy.rglob("*.mcap"))
    assert everything.nbytes <= 1.5 * store_bytes

    trial = store.trials.index[store.trials["task"] == "Knot_Tying"][0]
    path = store.path(trial)
    path.write_bytes(path.read_bytes())  # same bytes, new file: the trial changed
    rebuilt = open_cache(open_store(copy), ["Knot_Tying"], progress=False)
    after = _entries(copy)
    gone, new = set(built) - set(after), set(after) - set(built)
    assert len(gone) == len(new) == 1 and next(iter(gone)).startswith(trial)
    assert all(after[name] == built[name] for name in set(after) & set(built))
    assert not [p for p in (copy / ".cache").rglob("*") if is_temporary(p)]
    np.testing.assert_array_equal(rebuilt.flow[0][0].read(3), knots.flow[0][0].read(3))


def test_the_cache_of_an_earlier_version_is_removed(tiny_store, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy, ignore=shutil.ignore_patterns(".cache"))
    earlier = copy / ".cache" / "0123456789abcdef0123"
    (earlier / "data").mkdir(parents=True)
    (earlier / "settings.json").write_text('{"version": 1}')
    (earlier / "data" / "flow.memmap").write_bytes(b"\0" * 4096)
    open_cache(open_store(copy), ["Knot_Tying"], progress=False)
    assert not earlier.exists()


def test_a_damaged_cache_file_is_an_error_naming_it(tiny_store, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy, ignore=shutil.ignore_patterns(".cache"))
    cache = open_cache(open_store(copy), ["Knot_Tying"], progress=False)
    pack = cache.flow[0][0].path
    data = bytearray(pack.read_bytes())
    frame = 3
    data[int(cache.flow[0][0]._offsets[frame]) + 20] ^= 0xFF
    pack.write_bytes(bytes(data))
    with pytest.raises(SurgemeError, match=f"{pack}: frame 3 is damaged"):
        FramePack(pack).read(frame)
    pack.write_bytes(b"")
    with pytest.raises(SurgemeError, match="not a frame pack"):
        open_cache(open_store(copy), ["Knot_Tying"], progress=False)


def test_a_half_built_cache_of_a_killed_process_is_removed(tiny_store, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy, ignore=shutil.ignore_patterns(".cache"))
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    entry = copy / ".cache" / entry_key(open_store(copy), "Knot_Tying_B001")
    entry.mkdir(parents=True)
    abandoned = entry / f".flow-left.pack.tmp{int(gone.stdout)}-deadbeef"
    alive = entry / f".flow-left.pack.tmp{os.getpid()}-cafecafe"
    for path in (abandoned, alive):
        path.write_bytes(b"half written")
    open_cache(open_store(copy), ["Knot_Tying"], progress=False)
    assert not abandoned.exists() and alive.exists()


def test_missing_task_is_a_one_line_error(tiny_store):
    with pytest.raises(SurgemeError, match="no task Needle_Passing"):
        make_windows(open_store(tiny_store), tasks=["Needle_Passing"])
    with pytest.raises(SurgemeError, match="not a surgeme store"):
        open_store(tiny_store / "Suturing")


def test_sampler_order_depends_on_seed_and_epoch_and_ranks_split_it():
    def epoch_of(rank: int, world: int, epoch: int, seed: int = 0) -> list[int]:
        sampler = WindowSampler(23, 4, seed=seed, rank=rank, world=world, epoch=epoch)
        return [int(i) for _ in range(sampler.steps_per_epoch) for i in sampler.sample(None, 4)[0]]

    assert epoch_of(0, 1, 3) == epoch_of(0, 1, 3)
    assert epoch_of(0, 1, 3) != epoch_of(0, 1, 4) and sorted(epoch_of(0, 1, 4)) == list(range(23))
    assert epoch_of(0, 1, 3, seed=1) != epoch_of(0, 1, 3)
    shards = [epoch_of(rank, 3, 2) for rank in range(3)]
    assert len({len(s) for s in shards}) == 1  # padded: every rank takes the same number of steps
    assert set().union(*shards) == set(range(23)) and sum(map(len, shards)) == 24

    resumed = WindowSampler(23, 4, seed=0, epoch=3, step=2)
    assert resumed.sample(None, 4)[0].tolist() == epoch_of(0, 1, 3)[8:12]


def test_to_device_dequantises_after_the_move():
    centred = torch.tensor([0, 64, -32], dtype=torch.int16)  # a batch holds the stored value minus the offset
    batch = TensorDict({"flow": centred, "kinematics": torch.zeros(3)}, [3])
    moved = to_device(batch, "cpu")
    assert moved["flow"].dtype == torch.float32
    assert moved["flow"].tolist() == [0.0, 64 / FLOW_SCALE, -0.5]
