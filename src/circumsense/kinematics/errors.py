"""The one kinematics exception."""

from __future__ import annotations

from circumsense.errors import CircumsenseError


class KinematicsError(CircumsenseError, ValueError):
    """Kinematic inputs are unusable: too few cables, non-finite lengths, a radius <= 0, …"""
