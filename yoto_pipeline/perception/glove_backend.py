"""The glove backend: finds the six colour markers of each hand's glove (demo.glove) by HSV
thresholding of the left image, and the same markers again on the epipolar bands of the right image.

Every marker of both palettes has its own hue, so a pixel is classified by hue alone once it is
saturated and bright enough (the table, floor, robot and glove fabric are far less saturated).
Objects of a marker's hue are told apart by shape and size: a marker is a small round blob whose
radius agrees with the hand's other markers (and, once lifted, with its depth: the tracker checks
r_px = f * MARKER_RADIUS_M / z). Positions are refined to sub-pixel accuracy by a centroid weighted
with each pixel's colour membership (saturation ramp), computed identically in both views so that
anti-aliasing, compression and shading shift both views alike and cancel in the disparity.

Work per frame: one HSV conversion of the left image, a hue lookup, one connected-component pass
per marker colour inside that colour's bounding box; in the right image only small windows around
the epipolar segment of each marker found on the left.
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass

import cv2
import numpy as np

from ..demo import glove
from .backends import HANDS, KEYPOINTS, N_KEYPOINTS, HandDetection
from .errors import PerceptionError
from .stereo import StereoRig

_HUE_PERIOD = 180  # OpenCV 8-bit hue range
_MIN_HUE_GAP = 8.0  # OpenCV units (16 deg) between any two marker hues


@dataclass(frozen=True)
class GloveConfig:
    """Thresholds of the glove detector (8-bit HSV, OpenCV hue units of 2 degrees)."""
    s_min: int = 130                       # saturation of a marker's core pixels
    v_min: int = 50                        # value of a marker's core pixels
    soft_s: tuple[int, int] = (95, 215)    # saturation ramp of the sub-pixel membership weight
    s_split: int = 228                     # marker cores (pure colours) are at least this saturated; a
    min_core_px: int = 3                   # blob needs this many such pixels, and one too big for a
                                           # marker is split again at s_split
    hue_tol: float | None = None           # core hue tolerance; default 0.42 x the palette's least hue gap
    min_area_px: int = 4
    max_radius_px: float = 30.0
    fill_range: tuple[float, float] = (0.4, 0.98)   # blob area / bounding-box area (disc: 0.785)
    max_aspect: float = 2.8
    radius_ratio: tuple[float, float] = (0.45, 1.9)  # blob radius / the hand's reference radius
    max_hand_extent_m: float = 0.32        # no marker farther than this from the hand's others
    track_gate_px: float = 25.0            # search radius around last frame's position (plus motion)
    track_memory_frames: int = 5           # frames a hand's last position is used as a prior
    min_markers: int = 2                   # fewer markers seen: no detection of that hand
    z_range_m: tuple[float, float] = (0.2, 3.0)      # depths searched on the right epipolar band
    max_epipolar_px: float = 2.5


def _hue_cv(rgb: tuple[float, float, float]) -> float:
    return colorsys.rgb_to_hsv(*rgb)[0] * _HUE_PERIOD


def _hue_dist(h: np.ndarray, centre: float) -> np.ndarray:
    d = np.abs(np.asarray(h, np.float32) - centre) % _HUE_PERIOD
    return np.minimum(d, _HUE_PERIOD - d)


class GloveBackend:
    """Colour-marker glove detector (the default backend for synthetic demonstrations)."""

    name = "glove"
    marker_model = "glove"   # the tracker may fit demo.glove's marker layout to what it finds

    def __init__(self, config: GloveConfig | None = None,
                 palettes: dict[str, dict[str, tuple[float, float, float]]] | None = None,
                 marker_radius_m: float = glove.MARKER_RADIUS_M):
        self.config = config or GloveConfig()
        self.marker_radius_m = float(marker_radius_m)
        palettes = palettes or glove.PALETTES
        hues = []
        for hand in HANDS:
            if hand not in palettes or any(m not in palettes[hand] for m in KEYPOINTS):
                raise PerceptionError(f"glove palette of hand {hand} must name every marker of {KEYPOINTS}",
                                      hand=hand, source="glove palette")
            for m in KEYPOINTS:
                rgb = palettes[hand][m]
                if colorsys.rgb_to_hsv(*rgb)[1] < 0.6:
                    raise PerceptionError(f"marker {m} colour {rgb} is not saturated enough to be detected by hue",
                                          hand=hand, source="glove palette")
                hues.append(_hue_cv(rgb))
        self._hues = np.array(hues).reshape(len(HANDS), N_KEYPOINTS)
        flat = self._hues.ravel()
        gaps = np.abs(flat[:, None] - flat[None, :]) % _HUE_PERIOD
        gaps = np.minimum(gaps, _HUE_PERIOD - gaps) + np.eye(len(flat)) * _HUE_PERIOD
        least = float(gaps.min())
        if least < _MIN_HUE_GAP:
            i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
            names = [f"{HANDS[k // N_KEYPOINTS]} {KEYPOINTS[k % N_KEYPOINTS]}" for k in (i, j)]
            raise PerceptionError(f"markers {names[0]} and {names[1]} are only {2 * least:.1f} deg apart in hue; "
                                  f"the detector needs >= {2 * _MIN_HUE_GAP:.0f} deg", source="glove palette")
        self.hue_tol = float(self.config.hue_tol if self.config.hue_tol is not None else 0.42 * least)
        if 2 * self.hue_tol >= least:
            raise PerceptionError(f"hue tolerance {self.hue_tol:.1f} is too wide for the palette's least hue gap "
                                  f"{least:.1f} (OpenCV units)", source="glove palette")
        # hue value -> marker class (hand_index * 6 + marker_index), 255 = no marker hue
        lut = np.full(256, 255, np.uint8)
        hv = np.arange(_HUE_PERIOD)
        for k, centre in enumerate(flat):
            lut[:_HUE_PERIOD][_hue_dist(hv, centre) <= self.hue_tol] = k
        self._lut = lut
        self._state: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}

    # ----------------------------------------------------------------------- protocol
    def reset(self) -> None:
        self._state.clear()

    def detect(self, image: np.ndarray, frame: int, time_s: float = 0.0) -> dict[str, HandDetection]:
        img = np.ascontiguousarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise PerceptionError(f"left image must be RGB uint8 (H, W, 3), got {img.dtype} {img.shape}", frame=frame)
        hsv, label = self._label(img)
        boxes = self._class_boxes(label)
        out: dict[str, HandDetection] = {}
        for h, hand in enumerate(HANDS):
            cands = [self._candidates(hsv, label, h * N_KEYPOINTS + m, boxes.get(h * N_KEYPOINTS + m))
                     for m in range(N_KEYPOINTS)]
            det = self._select(hand, cands, hsv, frame)
            if det is not None:
                out[hand] = det
        return out

    def match_right(self, image: np.ndarray, detection: HandDetection, rig: StereoRig,
                    frame: int) -> HandDetection:
        """The same markers in the right image: per marker seen on the left, the blob of its colour
        in the window around its epipolar segment that lies on the epipolar line and agrees best in
        size (and with the depth the marker's apparent size suggests). The depths searched are those
        the hand's apparent marker size allows (x0.6 to x1.6), within z_range_m."""
        cfg = self.config
        h = HANDS.index(detection.hand)
        kp = detection.keypoints
        r_left = detection.radius_px if detection.radius_px is not None else np.full(N_KEYPOINTS, np.nan)
        out = np.full((N_KEYPOINTS, 2), np.nan)
        radius = np.full(N_KEYPOINTS, np.nan)
        area = np.full(N_KEYPOINTS, np.nan)
        conf = np.zeros(N_KEYPOINTS)
        seen = np.isfinite(kp).all(axis=1)
        if not seen.any():
            return HandDetection(detection.hand, out, conf, detection.chirality_score, radius, area)
        with np.errstate(divide="ignore", invalid="ignore"):
            z_guess = rig.focal_px * self.marker_radius_m / r_left
        ok_g = seen & np.isfinite(z_guess) & (z_guess > 0)
        z_lo, z_hi = cfg.z_range_m
        if ok_g.any():
            z_med = float(np.median(z_guess[ok_g]))
            z_lo, z_hi = max(z_lo, 0.6 * z_med), min(z_hi, 1.6 * z_med)
            if z_lo >= z_hi:
                z_lo, z_hi = cfg.z_range_m
        pad = np.where(np.isfinite(r_left), 2.0 * r_left, 8.0) + 4.0
        boxes = rig.epipolar_windows(kp, z_lo, z_hi, pad)
        guess = np.full((N_KEYPOINTS, 2), np.nan)
        if ok_g.any():
            guess[ok_g] = rig.project(rig.backproject_left(kp[ok_g], z_guess[ok_g]), "right")
        use = seen & (boxes[:, 0] >= 0)
        if not use.any():
            return HandDetection(detection.hand, out, conf, detection.chirality_score, radius, area)
        # one colour conversion over the union of the windows
        ux0, uy0 = boxes[use, 0].min(), boxes[use, 1].min()
        ux1, uy1 = boxes[use, 2].max(), boxes[use, 3].max()
        hsv_u, label_u = self._label(np.ascontiguousarray(image[uy0:uy1, ux0:ux1]))
        for m in np.flatnonzero(use):
            x0, y0, x1, y1 = boxes[m]
            k = h * N_KEYPOINTS + int(m)
            sub = (x0 - ux0, y0 - uy0, x1 - x0, y1 - y0)
            cands = self._candidates(hsv_u, label_u, k, sub)
            if not cands:
                continue
            uv = np.array([[c["x"] + ux0, c["y"] + uy0] for c in cands])
            epi = rig.epipolar_distance(np.repeat(kp[m:m + 1], len(cands), axis=0), uv)
            r_c = np.array([c["r"] for c in cands])
            rl = r_left[m] if np.isfinite(r_left[m]) else float(np.median(r_c))
            size = np.abs(np.log(np.maximum(r_c, 0.5) / max(rl, 0.5)))
            prior = (np.linalg.norm(uv - guess[m], axis=1) / max(8.0, 0.5 * float(np.linalg.norm(uv[0] - kp[m])))
                     if np.isfinite(guess[m]).all() else np.zeros(len(cands)))
            score = epi + 3.0 * size + prior
            score[epi > max(cfg.max_epipolar_px, 0.6 * rl)] = np.inf
            i = int(np.argmin(score))
            if not np.isfinite(score[i]):
                continue
            x, y, r, r_area, fill_q = self._refine(hsv_u, cands[i], k)
            out[m] = (x + ux0, y + uy0)
            radius[m] = r
            area[m] = np.pi * r_area ** 2
            conf[m] = self._confidence(r, r_area, fill_q, rl)
        return HandDetection(detection.hand, out, conf, detection.chirality_score, radius, area)

    @staticmethod
    def _confidence(r: float, r_area: float, fill_q: float, r_ref: float) -> float:
        """1 for a whole round blob of the expected size; lower when cut by an occluder (its area
        radius falls below its extent radius) or of a size unlike the hand's other markers."""
        if r <= 0 or r_area <= 0:
            return 0.0
        occ_q = min(r_area / r, r / r_area)
        size_q = min(r / r_ref, r_ref / r) if r_ref > 0 else 1.0
        return float(np.clip(occ_q ** 2 * np.sqrt(size_q) * (0.7 + 0.3 * fill_q), 0.0, 1.0))

    # ----------------------------------------------------------------------- internals
    def _label(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """HSV image and per-pixel marker class (255: not a saturated marker hue)."""
        cfg = self.config
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
        core = cv2.inRange(hsv, (0, cfg.s_min, cfg.v_min), (255, 255, 255))
        label = cv2.LUT(hsv[:, :, 0], self._lut)
        label[core == 0] = 255
        return hsv, label

    def _class_boxes(self, label: np.ndarray) -> dict[int, tuple[int, int, int, int]]:
        """Bounding box (x, y, w, h) of each marker class's pixels (classes with too few left out)."""
        ys, xs = np.nonzero(label != 255)
        if not len(ys):
            return {}
        cls = label[ys, xs]
        order = np.argsort(cls, kind="stable")
        cls, ys, xs = cls[order], ys[order], xs[order]
        starts = np.flatnonzero(np.r_[True, cls[1:] != cls[:-1]])
        ends = np.r_[starts[1:], len(cls)]
        out = {}
        for a, b in zip(starts, ends):
            if b - a >= self.config.min_area_px:
                x0, y0 = int(xs[a:b].min()), int(ys[a:b].min())
                out[int(cls[a])] = (x0, y0, int(xs[a:b].max()) - x0 + 1, int(ys[a:b].max()) - y0 + 1)
        return out

    def _candidates(self, hsv: np.ndarray, label: np.ndarray, k: int,
                    box: tuple[int, int, int, int] | None) -> list[dict]:
        """Round blobs of marker class k inside box (x, y, w, h): binary centroid, radius, fill and
        component mask (coordinates of the label image)."""
        if box is None:
            return []
        bx, by, bw, bh = box
        roi = cv2.compare(label[by:by + bh, bx:bx + bw], k, cv2.CMP_EQ)
        if bw <= 0 or bh <= 0 or not roi.any():
            return []
        return self._blobs(hsv, roi, bx, by, split=True)

    def _blobs(self, hsv: np.ndarray, mask: np.ndarray, bx: int, by: int, split: bool,
               s_ramp: tuple[int, int] | None = None) -> list[dict]:
        """Marker-like components of a binary mask whose top-left pixel is (bx, by). A component
        too big or too irregular for a marker may be a marker touching an object of its hue: the
        markers are pure colours, far more saturated than any object, so the component is split
        again at s_split and the parts kept if they are marker-like."""
        cfg = self.config
        n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        out = []
        for j in range(1, n):
            x, y, w, h, area = stats[j]
            if area < cfg.min_area_px:
                continue
            r_eq = np.sqrt(area / np.pi)
            fill = area / float(w * h)
            aspect = max(w, h) / max(min(w, h), 1)
            ok = r_eq <= cfg.max_radius_px and max(w, h) <= 2.6 * cfg.max_radius_px
            ok = ok and (area < 12 or (cfg.fill_range[0] <= fill <= cfg.fill_range[1] and aspect <= cfg.max_aspect))
            if ok:  # a marker is a pure colour: its core is saturated beyond any object colour
                comp_s = hsv[by + y:by + y + h, bx + x:bx + x + w, 1][labels[y:y + h, x:x + w] == j]
                ok = int(np.count_nonzero(comp_s >= cfg.s_split)) >= min(cfg.min_core_px, max(1, area // 4))
            if ok:
                c = {"x": cents[j][0] + bx, "y": cents[j][1] + by, "r": r_eq, "area": int(area), "fill": fill,
                     "box": (x + bx, y + by, w, h), "labels": labels, "j": j, "roi": (bx, by)}
                if s_ramp is not None:
                    c["s_ramp"] = s_ramp
                out.append(c)
            if split and area >= 2 * cfg.min_area_px:
                comp = labels[y:y + h, x:x + w] == j
                sub = comp & (hsv[by + y:by + y + h, bx + x:bx + x + w, 1] >= cfg.s_split)
                n_sub = int(sub.sum())
                if not ok or n_sub < 0.5 * area:  # not one pure marker: look for one inside
                    if n_sub >= cfg.min_area_px:
                        out += self._blobs(hsv, sub.astype(np.uint8), bx + x, by + y, split=False,
                                           s_ramp=(cfg.s_split - 20, 255))
        return out

    def _refine(self, hsv: np.ndarray, c: dict, k: int) -> tuple[float, float, float, float, float]:
        """Sub-pixel centroid and radius of one blob from soft colour membership weights, over the
        blob dilated by one pixel (anti-aliased rim) and nothing else of that colour."""
        cfg = self.config
        x, y, w, h = c["box"]
        H, W = hsv.shape[:2]
        x0, y0, x1, y1 = max(x - 2, 0), max(y - 2, 0), min(x + w + 2, W), min(y + h + 2, H)
        bx, by = c["roi"]
        lab = c["labels"]
        comp = np.zeros((y1 - y0, x1 - x0), np.uint8)
        ly0, lx0 = max(y0 - by, 0), max(x0 - bx, 0)
        ly1, lx1 = min(y1 - by, lab.shape[0]), min(x1 - bx, lab.shape[1])
        comp[ly0 + by - y0:ly1 + by - y0, lx0 + bx - x0:lx1 + bx - x0] = (lab[ly0:ly1, lx0:lx1] == c["j"])
        comp = cv2.dilate(comp, np.ones((3, 3), np.uint8))
        patch = hsv[y0:y1, x0:x1].astype(np.float32)
        s_lo, s_hi = c.get("s_ramp", cfg.soft_s)
        w_s = np.clip((patch[:, :, 1] - s_lo) * (1.0 / float(s_hi - s_lo)), 0.0, 1.0)
        w_h = _hue_dist(patch[:, :, 0], float(self._hues.ravel()[k])) <= 1.5 * self.hue_tol
        wgt = (w_s * (w_h & (patch[:, :, 2] >= 0.5 * cfg.v_min) & (comp > 0))).astype(np.float32)
        mom = cv2.moments(wgt)
        total = mom["m00"]
        if total <= 0:
            return c["x"], c["y"], c["r"], c["r"], 0.0
        cx = mom["m10"] / total + x0
        cy = mom["m01"] / total + y0
        # radius from the larger second moment (a uniform disc has variance r^2 / 4 along any axis):
        # a disc cut by an occluding edge keeps its full extent along the cut, unlike its area
        sxx, syy, sxy = mom["mu20"] / total, mom["mu02"] / total, mom["mu11"] / total
        lam = 0.5 * (sxx + syy) + np.sqrt(0.25 * (sxx - syy) ** 2 + sxy ** 2)
        r = float(2.0 * np.sqrt(max(lam - 1.0 / 12.0, 0.0)))
        r_area = float(np.sqrt(total / np.pi))
        fill_q = float(np.clip(1.0 - abs(c["fill"] - np.pi / 4) / 0.35, 0.0, 1.0)) if c["area"] >= 12 else 0.6
        return float(cx), float(cy), r, r_area, fill_q

    def _select(self, hand: str, cands: list[list[dict]], hsv: np.ndarray, frame: int) -> HandDetection | None:
        """Pick at most one blob per marker: near last frame's track, else near the hand's other
        markers, with a radius consistent with theirs."""
        cfg = self.config
        state = self._state.get(hand)
        if state is not None and frame - state[0] > cfg.track_memory_frames:
            state = None
        all_r = [c["r"] for cs in cands for c in cs]
        if not all_r:
            return None
        if state is not None and np.isfinite(state[2]).any():
            r_ref = float(np.nanmedian(state[2]))
        else:
            unique = [cs[0]["r"] for cs in cands if len(cs) == 1]
            r_ref = float(np.median(unique if unique else all_r))
        lo, hi = cfg.radius_ratio
        cands = [[c for c in cs if lo <= c["r"] / r_ref <= hi] for cs in cands]
        extent = cfg.max_hand_extent_m / self.marker_radius_m * r_ref
        chosen: list[dict | None] = [None] * N_KEYPOINTS
        if state is not None:
            gap = frame - state[0]
            gate = cfg.track_gate_px * gap + 2.0 * r_ref
            for m, cs in enumerate(cands):
                if cs and np.isfinite(state[1][m]).all():
                    d = [np.hypot(c["x"] - state[1][m, 0], c["y"] - state[1][m, 1]) for c in cs]
                    i = int(np.argmin(d))
                    if d[i] <= gate:
                        chosen[m] = cs[i]
        picked = [c for c in chosen if c is not None]
        if picked:
            anchor = np.median([[c["x"], c["y"]] for c in picked], axis=0)
        else:
            unique = [cs[0] for cs in cands if len(cs) == 1]
            pool = unique if unique else [c for cs in cands for c in cs]
            if not pool:
                return None
            anchor = np.median([[c["x"], c["y"]] for c in pool], axis=0)
        for m, cs in enumerate(cands):
            if chosen[m] is None and cs:
                d = [np.hypot(c["x"] - anchor[0], c["y"] - anchor[1]) for c in cs]
                i = int(np.argmin(d))
                if d[i] <= extent:
                    chosen[m] = cs[i]
        pos = np.array([[c["x"], c["y"]] if c is not None else [np.nan, np.nan] for c in chosen])
        if np.isfinite(pos).all(axis=1).sum() >= 2:  # drop outliers far from the others
            centre = np.nanmedian(pos, axis=0)
            far = np.hypot(*(pos - centre).T) > extent
            for m in np.flatnonzero(far):
                chosen[m] = None
        if sum(c is not None for c in chosen) < cfg.min_markers:
            return None
        kp = np.full((N_KEYPOINTS, 2), np.nan)
        radius = np.full(N_KEYPOINTS, np.nan)
        area = np.full(N_KEYPOINTS, np.nan)
        conf = np.zeros(N_KEYPOINTS)
        for m, c in enumerate(chosen):
            if c is None:
                continue
            x, y, r, r_area, fill_q = self._refine(hsv, c, HANDS.index(hand) * N_KEYPOINTS + m)
            kp[m] = (x, y)
            radius[m] = r
            area[m] = np.pi * r_area ** 2
            conf[m] = self._confidence(r, r_area, fill_q, r_ref)
        self._state[hand] = (frame, kp.copy(), radius.copy())
        return HandDetection(hand, kp, conf, 1.0, radius, area)
