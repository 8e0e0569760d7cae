"""MediaPipe's own runtime on videos, for comparison only (run in build/mediapipe-venv; `make mediapipe-venv`).

    build/mediapipe-venv/bin/python scripts/mediapipe_keypoints.py OUT.npz VIDEO [VIDEO ...]

Writes, per video, the hips (BlazePose landmarks 23 and 24) in pixels for every frame (nan where no
pose), and the seconds spent in decoding and pose estimation together.
"""

import sys
import time

import cv2
import mediapipe as mp
import numpy as np


def main(out: str, videos: list[str]) -> None:
    result = {}
    for video in videos:
        pose = mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1, smooth_landmarks=False)
        capture = cv2.VideoCapture(video)
        hips = []
        start = time.perf_counter()
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            found = pose.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)).pose_landmarks
            h, w = frame.shape[:2]
            if found is None:
                hips.append(np.full((2, 2), np.nan))
            else:
                hips.append([[found.landmark[i].x * w, found.landmark[i].y * h] for i in (23, 24)])
        result[f"{video}:seconds"] = np.array(time.perf_counter() - start)
        result[f"{video}:hips"] = np.asarray(hips, dtype=float)
        pose.close()
    np.savez(out, **result)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
