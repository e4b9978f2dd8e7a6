"""Accuracy on real photographs with per-pixel instance labels (the mBEST development set).

A labelled image holds ``0`` for background and ``k = 1..n`` for the k-th cord
(at a crossing a pixel carries one of the two cords' labels). Per cord:

prompts
    ``n_prompts`` pixels drawn (seeded) from the cord's label skeleton, as a
    user's clicks on the cable;
segmentation precision / recall
    share of the prompted result's trace nodes within ``tol_px`` of the cord's
    skeleton, and share of the skeleton within ``tol_px`` of a node;
traversal coverage
    share of the skeleton within ``tol_px`` of the *ordered path* (the longest
    selected strand, densified), i.e. how much of the cord one centreline walks.

Per image, the label-derived crossing count is the number of places where two
cords' labels touch (contact pixels within three cord widths are one place:
the lower cord's label is cut by the upper one and touches it on both sides) plus
the self-crossings of each cord: junction clusters of the cord's skeleton from
which at least four branches leave (counted on a circle around the cluster; a
spur or a T gives three).

The skeletons come from ``skimage.morphology.skeletonize`` (the evaluation
never uses the traced graph as its reference).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "CordScore",
    "label_crossings",
    "label_skeleton",
    "list_images",
    "load_labelled",
    "sample_prompts",
    "score_cord",
]


def list_images(folder: str | Path) -> list[Path]:
    """The photos of ``folder`` that have a ``*_labels.png`` beside them, sorted by name."""
    folder = Path(folder)
    return sorted(p for p in folder.glob("*.jpg") if (folder / f"{p.stem}_labels.png").is_file())


def load_labelled(photo: str | Path, min_piece_px: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """``(rgb (H, W, 3) uint8, labels (H, W) uint8)`` of one labelled photo.

    Label pieces smaller than ``min_piece_px`` (1-6 px specks along the borders
    between two other labels in this set) are set to background.
    """
    photo = Path(photo)
    bgr = cv2.imread(str(photo), cv2.IMREAD_COLOR)
    lab = cv2.imread(str(photo.with_name(f"{photo.stem}_labels.png")), cv2.IMREAD_GRAYSCALE)
    if bgr is None or lab is None:
        raise FileNotFoundError(f"{photo} or its labels cannot be read")
    for k in np.unique(lab)[1:]:
        _n, pieces, stats, _ = cv2.connectedComponentsWithStats((lab == k).astype(np.uint8), connectivity=8)
        small = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] < min_piece_px)
        small = small[small > 0]
        if len(small):
            lab[np.isin(pieces, small)] = 0
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), lab


def label_skeleton(labels: np.ndarray, k: int) -> np.ndarray:
    """Skeleton pixels (N, 2) ``(u, v)`` of cord ``k``'s label (scikit-image ``skeletonize``)."""
    v, u = np.nonzero(_skeletonize(labels == k))
    return np.column_stack([u, v]).astype(np.float64)


def sample_prompts(skeleton_uv: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` distinct skeleton pixels (n, 2), drawn with ``rng``."""
    idx = rng.choice(len(skeleton_uv), size=min(n, len(skeleton_uv)), replace=False)
    return skeleton_uv[np.sort(idx)]


def _densify(xy: np.ndarray, step: float = 0.5) -> np.ndarray:
    if len(xy) < 2:
        return xy
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    n = np.maximum(np.ceil(seg / step).astype(int), 1)
    t = np.concatenate([np.arange(k) / k for k in n])
    i = np.repeat(np.arange(len(seg)), n)
    return np.concatenate([xy[:-1][i] + t[:, None] * (xy[1:] - xy[:-1])[i], xy[-1:]])


@dataclass(frozen=True)
class CordScore:
    """One prompted cord's scores (shares in [0, 1])."""

    precision: float
    recall: float
    coverage: float

    @property
    def good(self) -> bool:
        """Both precision and recall >= 0.9 (the issue's segmentation criterion)."""
        return self.precision >= 0.9 and self.recall >= 0.9


def score_cord(nodes_px: np.ndarray, path_px: np.ndarray, skeleton_uv: np.ndarray, tol_px: float = 3.0) -> CordScore:
    """Precision and recall of ``nodes_px`` (K, 2) and coverage of ``path_px`` (P, 2) on a skeleton."""
    if len(nodes_px) == 0 or len(skeleton_uv) == 0:
        return CordScore(0.0, 0.0, 0.0)
    tree = cKDTree(skeleton_uv)
    d_nodes, _ = tree.query(nodes_px)
    d_sk, _ = cKDTree(nodes_px).query(skeleton_uv)
    cov = 0.0
    if len(path_px) >= 2:
        d_path, _ = cKDTree(_densify(np.asarray(path_px, dtype=np.float64))).query(skeleton_uv)
        cov = float(np.mean(d_path <= tol_px))
    return CordScore(float(np.mean(d_nodes <= tol_px)), float(np.mean(d_sk <= tol_px)), cov)


def _branches_on_circle(sk: np.ndarray, centre: np.ndarray, radius: float) -> int:
    """Separate runs, on a circle of ``radius`` around ``centre``, of the skeleton piece through ``centre``.

    Only the skeleton pixels inside the disc that are connected to the pixel
    nearest ``centre`` count, so other parts of the cord passing near do not.
    """
    h, w = sk.shape
    r = int(np.ceil(radius)) + 2
    cu, cv = round(centre[0]), round(centre[1])
    u0, v0 = max(cu - r, 0), max(cv - r, 0)
    win = sk[v0 : min(cv + r + 1, h), u0 : min(cu + r + 1, w)].astype(np.uint8)
    yy, xx = np.mgrid[: win.shape[0], : win.shape[1]]
    win &= ((xx + u0 - centre[0]) ** 2 + (yy + v0 - centre[1]) ** 2 <= (radius + 1.5) ** 2).astype(np.uint8)
    n, lab = cv2.connectedComponents(win, connectivity=8)
    if n <= 1:
        return 0
    sv, su = np.nonzero(win)
    k = int(np.argmin((su + u0 - centre[0]) ** 2 + (sv + v0 - centre[1]) ** 2))
    piece = (lab == lab[sv[k], su[k]]).astype(np.uint8)
    thick = cv2.dilate(piece, np.ones((3, 3), np.uint8)) > 0  # no diagonal slips through the circle
    m = max(64, int(4 * np.pi * radius))
    a = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
    u = np.clip(np.rint(centre[0] + radius * np.cos(a)).astype(int) - u0, 0, win.shape[1] - 1)
    v = np.clip(np.rint(centre[1] + radius * np.sin(a)).astype(int) - v0, 0, win.shape[0] - 1)
    on = thick[v, u]
    if on.all() or not on.any():
        return 0
    return int(np.count_nonzero(on & ~np.roll(on, 1)))


def label_crossings(labels: np.ndarray, merge_px: float | None = None) -> int:
    """Crossing count from the labels: cord contacts plus skeleton self-crossings (see module doc).

    ``merge_px`` defaults to three median cord widths.
    """
    ks = [int(k) for k in np.unique(labels) if k != 0]
    skeletons = {k: _skeletonize(labels == k) for k in ks}
    widths = []
    for k in ks:
        d = cv2.distanceTransform((labels == k).astype(np.uint8), cv2.DIST_L2, 3)
        if skeletons[k].any():
            widths.append(2.0 * float(np.median(d[skeletons[k]])))
    width = float(np.median(widths)) if widths else 10.0
    merge = 3.0 * width if merge_px is None else float(merge_px)
    return _contacts(labels, ks, merge) + sum(_self_crossings(skeletons[k], merge) for k in ks)


def _skeletonize(m: np.ndarray) -> np.ndarray:
    from skimage.morphology import skeletonize

    return skeletonize(m)


def _grown_components(m: np.ndarray, merge: float) -> tuple[int, np.ndarray]:
    """Components of ``m`` after dilation by ``merge / 2`` px (pixels ``merge`` apart join)."""
    r = max(1, round(merge / 2))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.connectedComponents(cv2.dilate(m.astype(np.uint8), disc), connectivity=8)


def _contacts(labels: np.ndarray, ks: list[int], merge: float) -> int:
    """Places where two cords' labels touch (contact pixels within ``merge`` px are one place)."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    count = 0
    for i, a in enumerate(ks):
        da = cv2.dilate((labels == a).astype(np.uint8), kernel) > 0
        for b in ks[i + 1 :]:
            contact = da & (labels == b)
            if contact.any():
                count += _grown_components(contact, merge)[0] - 1
    return count


def _self_crossings(sk: np.ndarray, merge: float) -> int:
    """Junction clusters of a cord's skeleton ``sk`` from which at least four branches leave."""
    nb = cv2.filter2D(sk.astype(np.uint8), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT)
    junction = sk & (nb >= 4)  # the pixel and >= 3 neighbours
    if not junction.any():
        return 0
    n, lab = _grown_components(junction, merge)
    count = 0
    for c in range(1, n):
        vv, uu = np.nonzero((lab == c) & junction)
        if _branches_on_circle(sk, np.array([uu.mean(), vv.mean()]), merge) >= 4:
            count += 1
    return count
