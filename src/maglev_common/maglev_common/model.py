"""The controllers' model of the plate: Table 2, eq. (1), (2), (4) and (11).

Everything here is the *model* the controllers know. The simulated truth
(:mod:`maglev_plant_sim.truth`) is built from first principles and differs from
it by a configurable model error, so that the disturbance eta of (1) is real.

Coordinates: y_j is the distance from the rigid frame to the plate at sensor j
(it grows when the plate moves down), h_j the air gap of magnet j. Magnets and
sensors are numbered as eq. (4) implies: 1 at (-x, +y), 2 at (-x, -y),
3 at (+x, +y), 4 at (+x, -y) in the body frame; sensor 4 is the redundant one.
All quantities in SI units (m, kg, N, A, s).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .jit import kernel

#: Corner signs (x, y) of magnets and sensors 1..4, as eq. (4) numbers them.
CORNER_SIGNS = np.array([[-1.0, 1.0], [-1.0, -1.0], [1.0, 1.0], [1.0, -1.0]])
#: Gap at which the plate rests on its screws, m (Sec. 4: gaps 0.8-5.5 mm).
REST_GAP = 5.5e-3


@dataclass(frozen=True)
class PlateModel:
    """Rigid-plate parameters of Table 2 and the matrices derived from them.

    Parameters
    ----------
    m : float
        Plate mass, kg.
    Jx, Jy : float
        Moments of inertia about the x_b and y_b axes, kg m^2.
    ldx, ldy : float
        Distances of the sensors from the centre along x and y, m.
    lfx, lfy : float
        Distances of the magnets (the forces) from the centre along x and y, m.
    g : float
        Gravitational acceleration, m/s^2.
    """

    m: float = 4.69  #: plate mass, kg
    Jx: float = 5.13e-2  #: moment of inertia about x_b, kg m^2
    Jy: float = 8.19e-2  #: moment of inertia about y_b, kg m^2
    ldx: float = 0.135  #: sensor distance from centre along x, m
    ldy: float = 0.144  #: sensor distance from centre along y, m
    lfx: float = 0.1825  #: magnet (force) distance from centre along x, m
    lfy: float = 0.117  #: magnet (force) distance from centre along y, m
    g: float = 9.81  #: gravitational acceleration, m/s^2

    @property
    def k1(self) -> float:
        """k_1 = J_x / (l_dy l_fy), kg (eq. 1)."""
        return self.Jx / (self.ldy * self.lfy)

    @property
    def k2(self) -> float:
        """k_2 = J_y / (l_dx l_fx), kg (eq. 1)."""
        return self.Jy / (self.ldx * self.lfx)

    @property
    def B(self) -> np.ndarray:
        """Force distribution matrix B of eq. (1), 3x4."""
        return np.array([[1.0, 1.0, 1.0, 1.0],
                         [1.0, -1.0, 1.0, -1.0],
                         [1.0, 1.0, -1.0, -1.0]])

    @property
    def P(self) -> np.ndarray:
        """Inertia matrix P of eq. (1), 3x3 (kg)."""
        m, k1, k2 = self.m, self.k1, self.k2
        return np.array([[0.0, -m / 2, -m / 2],
                         [-k1 / 2, k1 / 2, 0.0],
                         [-k2 / 2, 0.0, k2 / 2]])

    @property
    def input_matrix(self) -> np.ndarray:
        """P^-1 B of eq. (5): sensor accelerations per unit magnet force, 1/kg."""
        return np.linalg.solve(self.P, self.B)

    @property
    def V(self) -> np.ndarray:
        """Pseudo-inverse allocation V = B^+ P of eq. (11), 4x3 (kg)."""
        return self.weighted_V((1.0, 1.0, 1.0, 1.0))

    def weighted_V(self, w) -> np.ndarray:
        """The allocation (11) with a weight per magnet: V = W B^T (B W B^T)^-1 P, W = diag(w), 4x3 (kg).

        Of all forces F with B F = P v it gives the one with the least sum of F_j^2 / w_j, so a magnet with a
        smaller weight takes a smaller share of every input (and of the plate's weight); all weights equal give
        the paper's B^+ P.

        Parameters
        ----------
        w : sequence of 4 float
            Positive weights w_1..w_4.

        Returns
        -------
        ndarray, shape (4, 3)
        """
        w = np.asarray(w, dtype=float)
        if np.all(w == w[0]):
            return np.linalg.pinv(self.B) @ self.P  # (11) as the paper writes it
        B = self.B
        return (w[:, None] * B.T) @ np.linalg.solve((B * w) @ B.T, self.P)

    @property
    def rho(self) -> float:
        """rho = 1/k1 + 1/k2 + 1/m of eq. (15), 1/kg: the model's gamma_F."""
        return 1.0 / self.k1 + 1.0 / self.k2 + 1.0 / self.m

    @property
    def sensor_positions(self) -> np.ndarray:
        """Body-frame (x, y) of sensors 1..4, m."""
        return CORNER_SIGNS * np.array([self.ldx, self.ldy])

    @property
    def magnet_positions(self) -> np.ndarray:
        """Body-frame (x, y) of magnets 1..4, m."""
        return CORNER_SIGNS * np.array([self.lfx, self.lfy])

    @property
    def K(self) -> np.ndarray:
        """Gap map h = K y of eq. (4), 4x3, from sensors 1, 2, 3."""
        kx, ky = self.lfx / self.ldx, self.lfy / self.ldy
        return 0.5 * np.array([[kx + ky, 1 - ky, 1 - kx],
                               [kx - ky, 1 + ky, 1 - kx],
                               [-kx + ky, 1 - ky, 1 + kx],
                               [-kx - ky, 1 + ky, 1 + kx]])


@kernel
def magnet_d(h, d0, d1):
    """The identified d(h) = d0 + d1 h of the force law (2) (Fig. 3).

    Parameters
    ----------
    h : float or ndarray
        Air gap, m.
    d0 : float or ndarray
        Offset of d, A/sqrt(N).
    d1 : float or ndarray
        Slope of d, A/(sqrt(N) m).

    Returns
    -------
    float or ndarray
        d(h), A/sqrt(N) (broadcast over the arguments).
    """
    return d0 + d1 * h


@kernel
def magnet_force(i, h, d0, d1):
    """Magnet force of eq. (2): F = i^2 / d(h)^2.

    Parameters
    ----------
    i : float or ndarray
        Coil current, A.
    h : float or ndarray
        Air gap, m.
    d0, d1 : float or ndarray
        The force law's d(h) = d0 + d1 h (:func:`magnet_d`), A/sqrt(N) and A/(sqrt(N) m).

    Returns
    -------
    float or ndarray
        F, N.
    """
    return i ** 2 / magnet_d(h, d0, d1) ** 2


@kernel
def magnet_current(F, h, d0, d1):
    """Coil current of a force, eq. (12) (the inverse of (2)): i = d(h) sqrt(F).

    Parameters
    ----------
    F : float or ndarray
        Desired force, N; negative forces count as 0.
    h : float or ndarray
        Air gap, m.
    d0, d1 : float or ndarray
        The force law's d(h) = d0 + d1 h (:func:`magnet_d`), A/sqrt(N) and A/(sqrt(N) m).

    Returns
    -------
    float or ndarray
        i, A (>= 0).
    """
    return magnet_d(h, d0, d1) * np.sqrt(np.maximum(F, 0.0))


@dataclass(frozen=True)
class MagnetModel:
    """Identified force law (2): F_j = i_j^2 / d_j(h_j)^2 with affine d_j.

    d_j(h) = d0_j + d1_j h in A/sqrt(N); d1 close to lambda^-1/2 = 250
    A s/(kg m^3)^(1/2) (Fig. 3), d0 a small offset of the iron path.

    Parameters
    ----------
    d0 : tuple of 4 float
        Offsets d0_1..d0_4 of magnets 1..4, A/sqrt(N).
    d1 : tuple of 4 float
        Slopes d1_1..d1_4, A/(sqrt(N) m).
    lam : float
        lambda of the approximation F ~ lambda (i/h)^2 = lambda u (Sec. 3.2.3), N m^2/A^2.
    """

    d0: tuple = (0.025, 0.030, 0.020, 0.028)  #: A/sqrt(N)
    d1: tuple = (252.0, 247.0, 255.0, 246.0)  #: A/(sqrt(N) m)
    lam: float = 1.6e-5  #: lambda of F ~ lambda (i/h)^2 (Sec. 3.2.3), N m^2/A^2

    @cached_property
    def _d01(self) -> tuple[np.ndarray, np.ndarray]:
        """d0 and d1 as arrays, converted once."""
        return np.array(self.d0, dtype=float), np.array(self.d1, dtype=float)

    def d(self, h: np.ndarray) -> np.ndarray:
        """d_j(h_j) of the four magnets (:func:`magnet_d`).

        Parameters
        ----------
        h : array_like, shape (..., 4)
            Air gaps of magnets 1..4, m.

        Returns
        -------
        ndarray, shape (..., 4)
            d_j(h_j), A/sqrt(N).
        """
        return magnet_d(np.asarray(h, dtype=float), *self._d01)

    def force(self, i: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Magnet forces of eq. (2): F_j = i_j^2 / d_j(h_j)^2 (:func:`magnet_force`).

        Parameters
        ----------
        i : array_like, shape (..., 4)
            Coil currents of magnets 1..4, A.
        h : array_like, shape (..., 4)
            Air gaps, m.

        Returns
        -------
        ndarray, shape (..., 4)
            F_j, N.
        """
        return magnet_force(np.asarray(i, dtype=float), np.asarray(h, dtype=float), *self._d01)

    def current(self, F: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Coil currents of eq. (12), the inverse of (2): i_j = d_j(h_j) sqrt(F_j) (:func:`magnet_current`).

        Parameters
        ----------
        F : array_like, shape (..., 4)
            Desired forces of magnets 1..4, N; negative forces count as 0.
        h : array_like, shape (..., 4)
            Air gaps, m.

        Returns
        -------
        ndarray, shape (..., 4)
            i_j, A.
        """
        return magnet_current(np.asarray(F, dtype=float), np.asarray(h, dtype=float), *self._d01)


@dataclass(frozen=True)
class ControllerModel:
    """Everything the controllers assume about the plant.

    Parameters
    ----------
    plate : PlateModel
        The rigid plate of Table 2 and eq. (1), (4), (11).
    magnets : MagnetModel
        The identified force law (2).
    """

    plate: PlateModel = field(default_factory=PlateModel)
    magnets: MagnetModel = field(default_factory=MagnetModel)
