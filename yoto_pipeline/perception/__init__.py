"""Perception: hand keypoint backends (glove colour markers, MediaPipe), stereo lifting, hand pose
(paper Alg. 1), open/closed from contact, hand tracks; object observation and segmentation."""
from .backends import (HANDS, KEYPOINTS, HandBackend, HandDetection, available_backends, make_backend,
                       register_backend)
from .contact import ContactConfig
from .errors import PerceptionError
from .hand_pose import algorithm1, tcp_rotation
from .stereo import StereoRig
from .tracks import HandTrack, HandTracks, TrackingConfig, track_frames, track_hands

__all__ = ["HANDS", "KEYPOINTS", "ContactConfig", "HandBackend", "HandDetection", "HandTrack", "HandTracks",
           "PerceptionError", "StereoRig", "TrackingConfig", "algorithm1", "available_backends", "make_backend",
           "register_backend", "tcp_rotation", "track_frames", "track_hands"]
