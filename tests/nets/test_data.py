"""Pseudo-label parsing errors and the geometry of the augmented targets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from model.formats.errors import FormatError
from model.formats.pseudolabels import read_pseudo_labels
from model.nets import NetConfig
from model.train import TrainConfig, clip_from_kitti
from model.train.data import Augment, frame_targets


@pytest.mark.parametrize("text,line,field,message", [
    ("0 1 1.0 2.0 3.0\n1 1 1.0 2.0\n", 2, None, "expected 5 columns"),
    ("0 1 1.0 2.0 3.0\n\n0 2 1.0 x 3.0\n", 3, "y", "expected a number"),
    ("0.5 1 1.0 2.0 3.0\n", 1, "frame", "integer"),
    ("9 1 1.0 2.0 nan\n", 1, "z", "finite"),
    ("7 1 1.0 2.0 3.0\n", 1, "frame", "outside the clip"),
])
def test_pseudo_label_errors_name_line_and_field(tmp_path: Path, text: str, line: int, field: str | None,
                                                 message: str) -> None:
    path = tmp_path / "pl.txt"
    path.write_text(text)
    with pytest.raises(FormatError, match=message) as err:
        read_pseudo_labels(path, num_frames=5)
    assert (err.value.file, err.value.line, err.value.field) == ("pl.txt", line, field)


def test_flip_and_resize_keep_targets_consistent(tiny_kitti: tuple[Path, Path]) -> None:
    root, pseudo = tiny_kitti
    net = NetConfig.tiny()
    cfg = TrainConfig.tiny(input_size=(96, 256))
    clip = clip_from_kitti(root, "0000", net.classes, pseudo)
    plain = frame_targets(clip, 1, Augment(1.0, False, (0, 0)), cfg, net)
    flipped = frame_targets(clip, 1, Augment(1.0, True, (0, 0)), cfg, net)
    width = clip.image_size[0]
    np.testing.assert_allclose(flipped["boxes"][:3, 0].numpy(), width - 1 - plain["boxes"][:3, 2].numpy(), atol=1e-4)
    scaled = frame_targets(clip, 1, Augment(1.25, False, (10, 4)), cfg, net)
    np.testing.assert_allclose(scaled["boxes"][:3].numpy(), plain["boxes"][:3].numpy() * 1.25 + [10, 4, 10, 4],
                               atol=1e-3)
    for t in (plain, flipped, scaled):  # each 3D target projects through the canvas camera onto its box centre
        fx, _, cx, _ = t["camera"].numpy()
        for i in np.flatnonzero(t["c3d_mask"].numpy()):
            x, _, z = t["c3d"][i].numpy()
            box = t["boxes"][i].numpy()
            assert abs(fx * x / z + cx - (box[0] + box[2]) / 2) < 0.05
    np.testing.assert_allclose(scaled["extent"].numpy(), [10, 4, 10 + round(width * 1.25),
                                                          4 + round(clip.image_size[1] * 1.25)])
    assert float(scaled["image"][:, :4].abs().sum()) == 0.0  # zero padding above the shifted image
    hm = scaled["hm"].numpy()
    for i in range(3):
        ind = int(scaled["ind"][i])
        assert hm[int(scaled["cls"][i]), ind // hm.shape[2], ind % hm.shape[2]] == 1.0
