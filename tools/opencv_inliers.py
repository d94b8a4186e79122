"""OpenCV's epipolar inliers over several match orders, shared by the golden scripts of the matching tests.

cv2.findFundamentalMat samples with a fixed internal seed, so one call is one draw of LMedS or RANSAC, and one
LMedS draw moves precision and recall by a point or more. Feeding the same matches in other orders gives other
draws; the median over ORDERS of them (the first in the given order) is what uwdepth's median over seeds is
compared with.
"""

import cv2
import numpy as np

ORDERS = 10
METHODS = (("lmeds", cv2.FM_LMEDS, ()), ("ransac", cv2.FM_RANSAC, (3.0, 0.99)))


def inlier_stats(a, b, known, correct, method, args):
    """Inliers of the matches a[i] <-> b[i] (N x 2 pixel arrays): for the given order, the counts
    (inliers with known GT, correct inliers) and its precision and recall; over ORDERS orders, the median
    precision and recall. `known` and `correct` are boolean arrays over the matches."""
    precisions, recalls, first = [], [], None
    for k in range(ORDERS):
        order = np.arange(len(a)) if k == 0 else np.random.default_rng(k).permutation(len(a))
        _, mask = cv2.findFundamentalMat(a[order].astype(np.float32), b[order].astype(np.float32), method, *args)
        inl = np.zeros(len(a), bool)
        inl[order] = mask.ravel() == 1
        n_known_inl = int((inl & known).sum())
        ci = int((inl & correct).sum())
        precisions.append(ci / n_known_inl)
        recalls.append(ci / int(correct.sum()))
        if first is None:
            first = (n_known_inl, ci, precisions[0], recalls[0])
    return first + (float(np.median(precisions)), float(np.median(recalls)))
