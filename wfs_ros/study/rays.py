"""The direction grid of the study; ray casting is :func:`wfs_ros.core.geometry.rays_through_halfspaces`."""

from __future__ import annotations

import numpy as np


def sphere_grid(resolution_deg: float):
    """Longitude/latitude grid of unit directions in the model world frame (x front, y left, z up).

    Longitude ``theta`` in [0, 2 pi) (0 = front, pi/2 = left, pi = back, 3 pi/2 = right), latitude
    ``90 deg - phi`` with the colatitude ``phi`` in [0, pi] (both ends included), as the paper's
    ``v(r=1, theta, phi)``.  Returns ``lon (n_lon,)``, ``lat (n_lat,)`` (rad) and ``U (n_lat, n_lon, 3)``.
    """
    if not resolution_deg > 0:
        raise ValueError("resolution must be positive (degrees)")
    n_lon = max(4, int(round(360.0 / resolution_deg)))
    n_phi = max(3, int(round(180.0 / resolution_deg)) + 1)
    lon = np.linspace(0.0, 2.0 * np.pi, n_lon, endpoint=False)
    phi = np.linspace(0.0, np.pi, n_phi)
    lat = 0.5 * np.pi - phi
    P, T = np.meshgrid(phi, lon, indexing="ij")
    U = np.stack([np.sin(P) * np.cos(T), np.sin(P) * np.sin(T), np.cos(P)], axis=-1)
    return lon, lat, U
