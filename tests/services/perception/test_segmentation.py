import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from schemas.perception import ColorDictionary, HsvRange
from services.perception.segmentation import load_color_dictionary, segment


def hsv_image(hsv_patches: list[tuple[tuple[int, int, int], tuple[slice, slice]]], shape=(480, 640)) -> np.ndarray:
    """An RGB image, grey, with patches given in OpenCV HSV."""
    hsv = np.zeros((*shape, 3), np.uint8)
    hsv[..., 2] = 128  # grey: no saturation
    for color, (rows, cols) in hsv_patches:
        hsv[rows, cols] = color
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


SPINE = (slice(100, 300), slice(100, 130))  # 200 x 30 px, like a book spine at half a meter


@pytest.mark.parametrize("hue", [0, 4, 175, 179])
def test_red_is_found_on_both_sides_of_the_hue_wrap(colors, hue):
    seg = segment(hsv_image([((hue, 220, 200), SPINE)]), colors)
    assert [b.cls for b in seg.blobs] == ["R"]


@pytest.mark.parametrize("hue, expected", [(63, "G"), (116, "B"), (90, None), (25, None)])
def test_hues_between_the_classes_are_nobody(colors, hue, expected):
    seg = segment(hsv_image([((hue, 220, 200), SPINE)]), colors)
    assert [b.cls for b in seg.blobs] == ([expected] if expected else [])


def test_unsaturated_and_dark_pixels_are_no_class(colors):
    seg = segment(hsv_image([((0, 40, 200), SPINE), ((116, 220, 15), (slice(100, 300), slice(300, 330)))]), colors)
    assert seg.blobs == []


def test_centroid_and_area_of_a_rectangle(colors):
    blob = segment(hsv_image([((116, 220, 200), SPINE)]), colors).blobs[0]
    assert blob.centroid == pytest.approx((114.5, 199.5), abs=0.05)
    assert blob.area == pytest.approx(200 * 30, rel=0.01)  # the opening only rounds the corners
    assert blob.rectangularity > 0.98
    assert blob.interior.sum() < blob.area  # eroded away from the edges


def test_blobs_below_the_minimum_area_are_dropped(colors):
    side = int(np.sqrt(colors.min_blob_area)) - 2  # just too small, and survives the opening
    seg = segment(
        hsv_image([((63, 220, 200), (slice(50, 50 + side), slice(50, 50 + side))), ((63, 220, 200), SPINE)]), colors
    )
    assert len(seg.blobs) == 1 and seg.blobs[0].area > colors.min_blob_area


def test_speckle_noise_is_opened_away_and_pinholes_closed(colors):
    rng = np.random.default_rng(0)
    hsv = cv2.cvtColor(hsv_image([((116, 220, 200), SPINE)]), cv2.COLOR_RGB2HSV)
    speckles = rng.random(hsv.shape[:2]) < 0.02  # isolated single blue pixels all over
    hsv[speckles] = (116, 220, 200)
    holes = rng.random(hsv.shape[:2]) < 0.01
    holes[:, :100] = holes[:, 130:] = False  # single grey pixels inside the spine
    hsv[holes] = (0, 0, 128)
    seg = segment(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), colors)
    assert len(seg.blobs) == 1
    assert seg.blobs[0].area == pytest.approx(200 * 30, rel=0.02)


def test_adjacent_books_a_few_pixels_apart_stay_two_blobs(colors):
    gap = 12  # px; wider than the closing kernel
    seg = segment(
        hsv_image([((0, 220, 200), SPINE), ((0, 220, 200), (slice(100, 300), slice(130 + gap, 160 + gap)))]), colors
    )
    assert len(seg.blobs) == 2
    assert sorted(round(b.centroid[0]) for b in seg.blobs) == [114, 156 + gap - 12]


def test_touching_books_merge_into_one_wide_blob(colors):
    seg = segment(hsv_image([((0, 220, 200), SPINE), ((178, 220, 200), (slice(100, 300), slice(130, 160)))]), colors)
    assert len(seg.blobs) == 1  # both sides of the hue wrap join into one region
    assert seg.blobs[0].bbox[2] == 60
    assert seg.blobs[0].centroid[0] == pytest.approx(129.5, abs=0.1)


def test_two_colors_side_by_side_are_two_blobs(colors):
    seg = segment(hsv_image([((0, 220, 200), SPINE), ((63, 220, 200), (slice(100, 300), slice(130, 160)))]), colors)
    assert sorted(b.cls for b in seg.blobs) == ["G", "R"]


def test_the_label_image_numbers_classes_in_dictionary_order(colors):
    seg = segment(hsv_image([((116, 220, 200), SPINE), ((0, 220, 200), (slice(100, 300), slice(300, 330)))]), colors)
    labels = seg.label_image()
    order = list(colors.classes)
    assert labels.dtype == np.uint8 and labels.shape == (480, 640)
    assert labels[200, 115] == order.index("B") + 1 and labels[200, 315] == order.index("R") + 1
    assert labels[10, 10] == 0


def test_the_default_dictionary_has_red_green_blue_with_red_wrapping(colors):
    assert set(colors.classes) == {"R", "G", "B"}
    red_hues = [(r.lower[0], r.upper[0]) for r in colors.classes["R"].ranges]
    assert min(lo for lo, _ in red_hues) == 0 and max(hi for _, hi in red_hues) == 179


def test_adding_a_class_is_a_config_change(colors, tmp_path):
    raw = colors.model_dump()
    raw["classes"]["Y"] = {"ranges": [{"lower": [22, 120, 60], "upper": [34, 255, 255]}], "display_bgr": [0, 220, 220]}
    path = tmp_path / "colors.yaml"
    import yaml

    path.write_text(yaml.safe_dump(raw))
    seg = segment(hsv_image([((28, 220, 200), SPINE)]), load_color_dictionary(path))
    assert [b.cls for b in seg.blobs] == ["Y"]


def test_a_range_that_wraps_in_one_piece_is_rejected():
    with pytest.raises(ValidationError, match="two ranges"):
        HsvRange(lower=(170, 100, 50), upper=(10, 255, 255))
    with pytest.raises(ValidationError, match="outside"):
        HsvRange(lower=(0, 100, 50), upper=(200, 255, 255))


def test_a_dictionary_without_classes_is_rejected():
    with pytest.raises(ValidationError):
        ColorDictionary(classes={}, min_blob_area=100)


def test_a_non_rgb_image_is_a_clear_error(colors):
    with pytest.raises(ValueError, match="RGB"):
        segment(np.zeros((48, 64), np.uint8), colors)
