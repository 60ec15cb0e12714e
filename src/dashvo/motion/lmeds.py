"""Least-median-of-squares essential matrix, with the minimal solver of OpenCV's USAC
(`motion.estimator = "usac-lmeds"`).

`cv2.findEssentialMat(method=LMEDS)` spends nearly all its time in its five-point solver
(about 0.3 ms a sample: 134 samples, 40 ms an estimate on this project's machine). USAC's
solver is an order of magnitude faster. Here USAC draws the samples and keeps the model
whose median squared Sampson error over all points is least (its LMedS score; no local
optimisation, no polishing, and a threshold too small to end the sampling early, so every
one of `hypotheses` samples is tried), and the inliers are chosen by OpenCV's LMedS rule: a
squared error within (2.5 * 1.4826 * (1 + 5 / (n - 5)) * sqrt(median))^2. By default as many
samples as OpenCV's LMedS draws (`opencv_lmeds.lmeds_sample_count`): the same method, a sixth of
the time.
More samples are not better: on a dense cluster of features on a moving object, the least
median can be the cluster's motion, and more samples find it more often (bench/motion.py
--cluster: largest yaw error 0.16 deg with 134 samples, 0.33 with 300, 1.6 with 1000).
"""

from __future__ import annotations

import cv2
import numpy as np

from dashvo.motion.opencv_lmeds import lmeds_sample_count

_TINY_THRESHOLD_PX = 1e-3  # USAC's termination counts inliers at this: none, so no early stop


def _usac_params(hypotheses: int, confidence: float, seed: int) -> cv2.UsacParams:
    p = cv2.UsacParams()
    p.score = cv2.SCORE_METHOD_LMEDS
    p.sampler = cv2.SAMPLING_UNIFORM
    p.loMethod = cv2.LOCAL_OPTIM_NULL
    p.final_polisher = cv2.NONE_POLISHER
    p.maxIterations = hypotheses
    p.confidence = confidence
    p.threshold = _TINY_THRESHOLD_PX
    p.randomGeneratorState = seed
    return p


def squared_sampson(E: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """(N,) squared Sampson distances of normalised points x0, x1 (N, 2) under E (3, 3), as
    OpenCV's essential-matrix callback computes them (float32)."""
    h0 = np.c_[x0, np.ones(len(x0))]
    h1 = np.c_[x1, np.ones(len(x1))]
    Ex0 = h0 @ E.T
    Etx1 = h1 @ E
    num = np.einsum("ij,ij->i", h1, Ex0)
    den = Ex0[:, 0] ** 2 + Ex0[:, 1] ** 2 + Etx1[:, 0] ** 2 + Etx1[:, 1] ** 2
    return (num * num / den).astype(np.float32)


def lmeds_inliers(err: np.ndarray, model_points: int = 5) -> np.ndarray:
    """OpenCV's LMedS inlier rule on squared errors (N,): within the robust sigma of the
    median."""
    n = len(err)
    sigma = 2.5 * 1.4826 * (1 + 5.0 / max(n - model_points, 1)) * np.sqrt(np.median(err))
    sigma = max(sigma, 0.001)
    return err <= np.float32(sigma * sigma)


def find_essential_lmeds(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, hypotheses: int = 0,
                         confidence: float = 0.999, seed: int = 0
                         ) -> tuple[np.ndarray | None, np.ndarray]:
    """(E (3, 3) or None, inlier mask (N,) bool) from pixel positions (N, 2) float64 in two
    views of camera K, by least median of squares over `hypotheses` five-point samples (0:
    OpenCV's LMedS count at `confidence`, as `motion.lmeds_hypotheses`) drawn by a generator
    seeded with `seed`."""
    n = len(p0)
    if n < 5:
        return None, np.zeros(n, bool)
    params = _usac_params(hypotheses or lmeds_sample_count(confidence), confidence, seed)
    E, _ = cv2.findEssentialMat(p0, p1, K, K, None, None, params)
    if E is None or E.shape[0] < 3:
        return None, np.zeros(n, bool)
    E = E[:3]
    Kinv = np.linalg.inv(K)
    x0 = p0 @ Kinv[:2, :2].T + Kinv[:2, 2]
    x1 = p1 @ Kinv[:2, :2].T + Kinv[:2, 2]
    return E, lmeds_inliers(squared_sampson(E, x0, x1))
