"""`python -m model.train.synthetic`: the checkpoint recipe, end to end at a toy size, and its resumption."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from model.formats.kitti import load_sequence
from model.formats.pseudolabels import read_pseudo_labels
from model.nets import load_model
from model.train.synthetic import SyntheticRecipe, clip_root, label_file, main, pseudo_dir


def test_recipe_trains_a_loadable_checkpoint_records_held_out_metrics_and_resumes(
        tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    recipe = SyntheticRecipe(train_clips=1, heldout_clips=1, frames=12, width=624, height=188, net="tiny",
                             train={"batch_size": 2, "input_size": [192, 640], "max_steps": 2, "warmup_iters": 1,
                                    "max_objects": 8, "reid_ids_per_batch": 3, "reid_crops_per_id": 2})
    record = main(tmp_path, recipe)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved == json.loads(json.dumps(record))
    assert saved["training"]["steps"] == 8  # 2 steps x 4 stages
    assert set(saved["training"]["losses"]) == {"reid", "det", "3drl", "assoc"}
    assert saved["pseudolabels"]["0000"]["labels"] > 0
    assert len(saved["pseudolabels"]["0000"]["labels_sha256"]) == 64
    assert {"python", "torch", "numpy", "pycolmap", "cpu", "cpu_id", "cpu_vector_isa",
            "torch_cpu_capability"} <= set(saved["environment"])
    # SfM labelled the same clip rendered at KITTI's resolution: the same objects, with the same ids
    full = load_sequence(clip_root(tmp_path, "0000", (1242, 375)), "0000", require_labels=True)
    assert full.image_size == (1242, 375)
    labelled = read_pseudo_labels(pseudo_dir(tmp_path, recipe, "0000") / "labels.txt", full.num_frames)
    assert {track for _, track in labelled} <= {o.track_id for o in full.labels}
    assert set(saved["heldout"]["tracking"]) == {"baseline", "+3d", "baseline_network"}
    depth = saved["heldout"]["depth"]
    assert depth["sfm_labels"]["all"]["count"] > 0
    assert depth["network"]["all"]["count"] >= depth["network_on_sfm_labelled"]["all"]["count"]
    model = load_model(tmp_path / "train" / "model.pt")
    assert model.config.classes == ("Car", "Pedestrian", "Cyclist")
    # the "+ GNN" rows' network: the same detector, no 3DRL, its own association head
    assert saved["training_no3d"]["steps"] == 2 and set(saved["training_no3d"]["losses"]) == {"gnn"}
    no3d = load_model(tmp_path / "train-no3d" / "model.pt")
    assert no3d.rep3d is None and no3d.association.gnn is not None
    assert all(v.equal(no3d.state_dict()[k]) for k, v in model.state_dict().items() if k.startswith("backbone."))
    no3d_stamp = (tmp_path / "train-no3d" / "model.pt").stat().st_mtime_ns
    # the paper's baseline network: the whole schedule without any 3D label, so its detector differs too
    assert saved["training_baseline"]["steps"] == 8
    assert set(saved["training_baseline"]["losses"]) == {"reid", "det", "3drl", "assoc"}
    assert saved["training_baseline"]["losses"]["det"]["depth"] == 0.0
    plain = load_model(tmp_path / "train-baseline" / "model.pt")
    assert plain.rep3d is None
    assert not all(v.equal(plain.state_dict()[k]) for k, v in model.state_dict().items() if k.startswith("backbone."))
    plain_stamp = (tmp_path / "train-baseline" / "model.pt").stat().st_mtime_ns

    stamp = (tmp_path / "train" / "model.pt").stat().st_mtime_ns
    # every stage's output is there: nothing is redone (the CLI's --train-seed 0 is TrainConfig's own seed)
    again = main(tmp_path, dataclasses.replace(recipe, train={**recipe.train, "seed": 0}), evaluate=False)
    assert (tmp_path / "train" / "model.pt").stat().st_mtime_ns == stamp
    assert again["training"]["steps"] == 8
    assert again["seconds"] == saved["seconds"]  # skipped stages keep the seconds of the run that did them
    assert again["heldout"] == saved["heldout"]  # the same network: its evaluation is kept, not dropped
    assert not (tmp_path / "train" / "checkpoint.pt").exists()  # the resume state goes once model.pt is there

    # labels of an earlier labeller (other settings in report.json) are made again, and the network trained again
    report_file = pseudo_dir(tmp_path, recipe, "0000") / "report.json"
    report = json.loads(report_file.read_text())
    report["config"]["assign"]["max_size_ratio"] = None
    report_file.write_text(json.dumps(report))
    relabelled = main(tmp_path, recipe, evaluate=False)
    assert json.loads(report_file.read_text())["config"]["assign"]["max_size_ratio"] == 1.25
    assert (tmp_path / "train" / "model.pt").stat().st_mtime_ns != stamp
    assert (tmp_path / "train-no3d" / "model.pt").stat().st_mtime_ns != no3d_stamp  # made from the new network
    assert (tmp_path / "train-baseline" / "model.pt").stat().st_mtime_ns == plain_stamp  # it learns no label
    assert relabelled["training"]["steps"] == 8 and "pseudolabel" in relabelled["seconds"]
    assert "heldout" not in relabelled  # the evaluation of the network trained on the old labels is dropped

    # more training clips over the same folder: a new clip, so every network is trained again
    stamp, no3d_stamp = ((tmp_path / f / "model.pt").stat().st_mtime_ns for f in ("train", "train-no3d"))
    more = main(tmp_path, dataclasses.replace(recipe, train_clips=2), evaluate=False)
    assert " --train-clips 2 --set " in more["command"] and (tmp_path / "clips" / "0002").is_dir()
    assert all((tmp_path / f / "model.pt").stat().st_mtime_ns != old
               for f, old in (("train", stamp), ("train-no3d", no3d_stamp), ("train-baseline", plain_stamp)))

    # other training settings over the same folder: every network is trained again; other clips are refused
    networks = ("train", "train-no3d", "train-baseline")
    stamps = [(tmp_path / f / "model.pt").stat().st_mtime_ns for f in networks]
    longer = dataclasses.replace(recipe, train_clips=2, train={**recipe.train, "max_steps": 3})
    assert main(tmp_path, longer, evaluate=False)["training_baseline"]["steps"] == 12
    assert all((tmp_path / f / "model.pt").stat().st_mtime_ns != old for f, old in zip(networks, stamps))
    assert json.loads((tmp_path / "recipe.json").read_text())["train"]["max_steps"] == 3
    with pytest.raises(ValueError, match=r"holds clips made with frames=12 \(recipe.json\), this recipe has frames=20"):
        main(tmp_path, dataclasses.replace(longer, frames=20), evaluate=False)
    assert json.loads((tmp_path / "recipe.json").read_text())["frames"] == 12  # the refused run changed nothing

    # a network saved, or left to resume, in another checkpoint format version (an older version of this code)
    # is trained again
    old_format = torch.load(tmp_path / "train-baseline" / "model.pt", weights_only=True)
    old_format["version"] -= 1
    torch.save(old_format, tmp_path / "train-baseline" / "model.pt")
    torch.save(old_format, tmp_path / "train-no3d" / "checkpoint.pt")
    stamps = [(tmp_path / f / "model.pt").stat().st_mtime_ns for f in networks]
    main(tmp_path, longer, evaluate=False)
    said = capfd.readouterr().out
    assert "cannot read train-baseline/model.pt: field 'version': checkpoint format version" in said
    assert "cannot read train-no3d/checkpoint.pt: field 'version'" in said
    assert [(tmp_path / f / "model.pt").stat().st_mtime_ns == old for f, old in zip(networks, stamps)] == [
        True, False, False]
    assert load_model(tmp_path / "train-baseline" / "model.pt").rep3d is None

    # Table 4's other supervision: every object's true centre
    truth_file = label_file(tmp_path, dataclasses.replace(recipe, labels="truth"), "0000")
    seq = load_sequence(clip_root(tmp_path, "0000"), "0000", require_labels=True)
    truth = read_pseudo_labels(truth_file, seq.num_frames)
    objects = [o for o in seq.labels if o.has_3d and o.track_id >= 0]
    assert len(truth) == len(objects) > saved["pseudolabels"]["0000"]["labels"]
    assert all(abs(truth[(o.frame, o.track_id)] - o.center_3d).max() < 1e-3 for o in objects)


def test_training_options_over_the_recipe_are_checked_and_recorded_in_its_command(tmp_path: Path) -> None:
    recipe = SyntheticRecipe()
    recipe.set_training(["w_depth=0.02", "depth_stages=det,3drl,assoc", "w_3d=0.03"])
    assert recipe.train["w_depth"] == 0.02 and recipe.train["depth_stages"] == ("det", "3drl", "assoc")
    command = recipe.command(tmp_path)
    assert command == (f".venv/bin/python -m model.train.synthetic --out {tmp_path} --labels sfm --train-seed 0"
                       " --set depth_stages=det,3drl,assoc --set w_depth=0.02")  # w_3d 0.03 is the recipe's own
    again = SyntheticRecipe()
    again.set_training(command.split(" --set ")[1:])
    assert again == recipe
    assert SyntheticRecipe().command(tmp_path).endswith("--train-seed 0")
    assert dataclasses.replace(recipe, train_clips=32).command(tmp_path) == command.replace(
        "--train-seed 0", "--train-seed 0 --train-clips 32")
    with pytest.raises(ValueError, match="w_dept"):
        recipe.set_training(["w_dept=1"])
    with pytest.raises(ValueError, match="training option w_depth"):
        recipe.set_training(["w_depth=deep"])
    assert recipe.train["w_depth"] == 0.02  # a rejected assignment changes nothing
    cli = subprocess.run([sys.executable, "-m", "model.train.synthetic", "--out", str(tmp_path / "x"),
                          "--set", "epochs_det=two"], check=False, capture_output=True, text=True)
    assert cli.returncode == 2 and "training option epochs_det: expected int" in cli.stderr
    cli = subprocess.run([sys.executable, "-m", "model.train.synthetic", "--out", str(tmp_path / "x"),
                          "--train-clips", "0"], check=False, capture_output=True, text=True)
    assert cli.returncode == 2 and "--train-clips must be at least 1, got 0" in cli.stderr
    assert not (tmp_path / "x").exists()


def test_two_jobs_train_the_baseline_network_beside_the_full_one_as_one_job_would(
        tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    recipe = SyntheticRecipe(train_clips=1, heldout_clips=0, frames=8, width=416, height=128, net="tiny",
                             sfm_width=416, sfm_height=128,
                             train={"batch_size": 2, "input_size": [128, 416], "max_steps": 2, "warmup_iters": 1,
                                    "max_objects": 8, "reid_ids_per_batch": 3, "reid_crops_per_id": 2})
    threads = torch.get_num_threads()
    try:
        record = main(tmp_path, recipe, evaluate=False, jobs=2)
        assert "baseline network: train" in capfd.readouterr().out  # the second process's progress
        assert record["jobs"] == 2 and record["training_baseline"]["steps"] == 8
        assert record["seconds"]["train_baseline"] > 0
        assert record["training"]["steps"] == 8 and (tmp_path / "train-no3d" / "model.pt").is_file()
        beside = load_model(tmp_path / "train-baseline" / "model.pt").state_dict()
        assert torch.get_num_threads() == threads  # main gives the cores back once the second process ends
        # one job at the second process's threads trains the same network
        (tmp_path / "train-baseline" / "model.pt").unlink()
        torch.set_num_threads(max(1, threads // 2))
        alone = main(tmp_path, recipe, evaluate=False, jobs=1)
        assert alone["training"] == record["training"]
        assert all(v.equal(beside[k]) for k, v in load_model(tmp_path / "train-baseline" / "model.pt").state_dict().items())
    finally:
        torch.set_num_threads(threads)
    with pytest.raises(ValueError, match="jobs must be 1 or 2, got 3"):
        main(tmp_path, recipe, jobs=3)


CHILD_OF_A_KILLED_PARENT = """
import multiprocessing, os, signal, sys, time
sys.path.insert(0, {root!r})
from model.train.synthetic import exit_with_parent


def child(parent, armed):
    if {watch}:
        exit_with_parent(parent, every=0.1)
    armed.send(True)
    time.sleep(60)  # past the test's deadline: only the watch may end it sooner


if __name__ == "__main__":
    context = multiprocessing.get_context("spawn")
    wait_for, armed = context.Pipe(duplex=False)
    process = context.Process(target=child, args=(os.getpid(), armed))
    process.start()
    print(process.pid, flush=True)
    wait_for.poll(120)  # the spawned child's imports take seconds, more on a loaded machine
    os.kill(os.getpid(), signal.SIGKILL)
"""


def _running(pid: int) -> bool:
    """Whether the process is alive (a zombie, dead but not yet reaped by its new parent, is not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("watch", [True, False])
def test_the_baseline_networks_process_ends_when_its_parent_is_killed(tmp_path: Path, watch: bool) -> None:
    """`make checkpoint`'s parent killed with SIGKILL (or SIGTERM) runs no cleanup; its child must stop itself."""
    script = tmp_path / "parent.py"
    script.write_text(CHILD_OF_A_KILLED_PARENT.format(root=str(Path(__file__).resolve().parents[2]), watch=watch))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    try:
        parent.wait(timeout=150)
        # A watched child ends within its 0.1 s poll once the parent is gone (20 s: room for a loaded machine);
        # an unwatched one, the control, would still be asleep long after that poll.
        deadline = time.monotonic() + (20 if watch else 2)
        while _running(child) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _running(child) != watch
    finally:
        if _running(child):
            os.kill(child, signal.SIGKILL)
        parent.stdout.close()
