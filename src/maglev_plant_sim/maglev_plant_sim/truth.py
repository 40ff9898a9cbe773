"""Truth parameters of the simulated plate (the "real" test bed).

The controllers only know :mod:`maglev_common.model` (Table 2 and the
identified force law (2)). The truth starts from the same nominal numbers and
perturbs them by a configurable model error, adds what the model leaves out
(Remark 1: force-law errors, magnetic saturation, plate vibrations, a current
loop, sensor noise and quantisation, mechanical stops), so that the disturbance
eta of eq. (1) is real and not just an artefact of the controller.

All quantities are SI (m, kg, N, A, s). Per-magnet and per-sensor tuples are
ordered 1..4 as eq. (4) numbers them: 1 at (-x, +y), 2 at (-x, -y),
3 at (+x, +y), 4 at (+x, -y).

Setting every ``*_err`` to zero, ``bend_enabled=False``, ``f_sat=0`` and the
sensor noise and quantisation to zero (see :meth:`TruthParameters.ideal`) makes
the plate's equations of motion those of the controllers' model, eq. (1) with
(2), between the mechanical stops. What remains is the current loop: the coil
currents follow the command with the first-order lag ``tau_i``, which the model
does not have.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from maglev_common.model import REST_GAP, MagnetModel, PlateModel

_PM = PlateModel()
_MM = MagnetModel()

#: sign(x_j * y_j) at corners 1..4: the saddle (twist) pattern.
SADDLE = (-1.0, 1.0, 1.0, -1.0)

#: Value of the bilinear twist shape x*y/(l_fx*l_fy) at the sensor corners
#: (it is +-1 at the magnet corners by normalisation): 0.9105.
_SENSOR_TWIST = (_PM.ldx * _PM.ldy) / (_PM.lfx * _PM.lfy)

#: Admixture of a bending shape w_b = (x^2 - <x^2>)/(l_fx^2 - <x^2>),
#: <x^2> = J_y/m, to the twist mode (the real plate is not doubly symmetric).
#: w_b is mass-orthogonal to heave and tilt, equals 1 at the magnet corners and
#: only 0.048 at the sensor corners (l_dx^2 = 0.0182 m^2 ~ <x^2> = 0.0175 m^2).
#: Without it the mode would be exactly orthogonal to the force patterns of the
#: pseudo-inverse allocation (11) and could never destabilise the MBC or MFC (14),
#: contrary to Remark 9. The sign is the one for which the un-notched loop
#: (observer/differentiator phase lag) feeds energy into the mode.
BEND_MIX = -0.10
_X2 = _PM.Jy / _PM.m
_SENSOR_BEND = (_PM.ldx ** 2 - _X2) / (_PM.lfx ** 2 - _X2)

_TUPLE4 = ("d0", "d1", "d_err", "bend_shape_f", "bend_shape_d")


def _p(default, doc: str):
    """A truth parameter: its default and its one-line description with units (:meth:`TruthParameters.doc`)."""
    return field(default=default, metadata={"doc": doc})


@dataclass(frozen=True)
class TruthParameters:
    """Every parameter of the simulated plant, SI units, with its reason.

    Each field's one-line description is :meth:`doc`; the comments in the source give the reasons.
    The true values the plant uses are the properties ``*_true``.

    Parameters
    ----------
    m : float
        Nominal plate mass (Table 2), kg.
    m_err, Jx_err, Jy_err : float
        Relative errors of the true mass and moments of inertia, - (true = nominal (1 + err)), > -1.
    Jx, Jy : float
        Nominal moments of inertia about x_b and y_b (Table 2), kg m^2.
    ldx, ldy : float
        Sensor offsets along x and y, m.
    lfx, lfy : float
        Magnet (force) offsets along x and y, m.
    g : float
        Gravitational acceleration, m/s^2.
    d0 : tuple of 4 float
        Offsets d0_1..d0_4 of the force law d_j(h) = d0_j + d1_j h, A/sqrt(N).
    d1 : tuple of 4 float
        Slopes d1_1..d1_4 of d_j(h), A/(sqrt(N) m).
    d_err : tuple of 4 float
        Relative errors e_1..e_4 of d_j per magnet, - (true d = d (1 + e)).
    f_sat : float
        Iron saturation force, N (F = F0 / (1 + F0/f_sat); 0 disables it).
    tau_i : float
        Time constant of the first-order current loop, s.
    i_min, i_max : float
        Coil current limits, A.
    bend_enabled : bool
        Include the lightly damped plate bending (twist) mode (Remark 9).
    bend_omega : float
        Structural (zero-current) frequency of the bending mode, rad/s.
    bend_zeta : float
        Damping ratio of the bending mode, -.
    bend_mass : float
        Modal mass of the bending mode, kg.
    bend_shape_f, bend_shape_d : tuple of 4 float
        Mode shape at the magnet and at the sensor corners 1..4, -.
    noise_std : float
        Standard deviation of the white sensor noise, m.
    quant : float
        Quantisation step of the sensor readings, m (0: none).
    h_rest : float
        Gap at which the plate rests on the screws, m.
    k_stop, c_stop : float
        Screw contact stiffness (N/m) and damping (N s/m) per corner.
    k_face, c_face : float
        Magnet-face contact (h < 0) stiffness (N/m) and damping (N s/m).

    Raises
    ------
    ValueError
        For a value of the wrong type, non-finite or out of its range (the message names it).
    """

    # --- rigid plate: nominal Table 2 and relative model error ----------------
    #: 4.69 kg: plate mass of Table 2 (nominal, what the model uses).
    m: float = _p(_PM.m,
                 "Nominal plate mass (Table 2), kg.")
    #: +0.02 (-): true mass 2 % above Table 2 (bolts, yokes, cables weighed
    #: with the plate but not in the identified value), gives a real eta.
    m_err: float = _p(0.02,
                     "Relative error of the true mass against m, - (true = m (1 + m_err)).")
    #: 5.13e-2 kg m^2: Table 2 moment of inertia about x_b (nominal).
    Jx: float = _p(_PM.Jx,
                  "Nominal moment of inertia about x_b, kg m^2.")
    #: +0.03 (-): J_x 3 % above Table 2 (inertias are estimated from CAD, the
    #: iron packs at the corners make them uncertain), part of eta.
    Jx_err: float = _p(0.03,
                      "Relative error of the true J_x, -.")
    #: 8.19e-2 kg m^2: Table 2 moment of inertia about y_b (nominal).
    Jy: float = _p(_PM.Jy,
                  "Nominal moment of inertia about y_b, kg m^2.")
    #: -0.03 (-): J_y 3 % below Table 2, opposite sign to J_x so that the two
    #: tilt channels see different errors.
    Jy_err: float = _p(-0.03,
                      "Relative error of the true J_y, -.")
    #: 0.135 m: sensor offset along x, Table 2 (geometry is measured exactly).
    ldx: float = _p(_PM.ldx,
                   "Sensor offset along x, m.")
    #: 0.144 m: sensor offset along y, Table 2.
    ldy: float = _p(_PM.ldy,
                   "Sensor offset along y, m.")
    #: 0.1825 m: magnet (force) offset along x, Table 2.
    lfx: float = _p(_PM.lfx,
                   "Magnet (force) offset along x, m.")
    #: 0.117 m: magnet (force) offset along y, Table 2.
    lfy: float = _p(_PM.lfy,
                   "Magnet (force) offset along y, m.")
    #: 9.81 m/s^2: gravitational acceleration, Table 2.
    g: float = _p(_PM.g,
                 "Gravitational acceleration, m/s^2.")

    # --- electromagnets: force law (2) with d_true = d_model * (1 + e_j) ------
    #: (0.025, 0.030, 0.020, 0.028) A/sqrt(N): offsets of the identified affine
    #: d_j(h) = d0_j + d1_j h of model.py (Fig. 3), the nominal force law.
    d0: tuple = _p(_MM.d0,
                  "Offsets d0_1..d0_4 of the force law d_j(h) = d0_j + d1_j h, A/sqrt(N).")
    #: (252, 247, 255, 246) A/(sqrt(N) m): slopes of the identified d_j(h).
    d1: tuple = _p(_MM.d1,
                  "Slopes d1_1..d1_4 of the force law d_j(h), A/(sqrt(N) m).")
    #: (+0.03, -0.02, +0.02, -0.01) (-): relative error e_j of d_j per magnet
    #: (identification error, Remark 1); F ~ 1/d^2 so the true forces are
    #: -5.7 %, +4.1 %, -3.9 %, +2.0 % off; spread between magnets with a
    #: non-zero saddle component so that rigid-body commands leak into the
    #: twist mode.
    d_err: tuple = _p((0.03, -0.02, 0.02, -0.01),
                     "Relative errors e_1..e_4 of d_j per magnet, - (true d = d (1 + e)).")
    #: 2000 N: mild iron saturation, F = F0 / (1 + F0/f_sat) with F0 = i^2/d^2
    #: (flux ~ sqrt(F0)). 0.6 % force loss at hover (11.7 N), ~10 % at 8 A and
    #: 2 mm (F0 = 230 N), ~50 % only at tiny gaps. 0 disables it.
    f_sat: float = _p(2000.0,
                     "Iron saturation force, N (F = F0 / (1 + F0/f_sat); 0 disables it).")

    # --- current driver -------------------------------------------------------
    #: 0.2 ms: first-order current-loop time constant (industrial current
    #: controller of the GIN-SAC3x3, a fraction of a millisecond; Sec. 2 says
    #: field dynamics are fast thanks to lamination and current control).
    tau_i: float = _p(0.2e-3,
                     "Time constant of the first-order current loop, s.")
    #: 0 A: lower current limit (unipolar drivers, Sec. 4: 0 - 8 A).
    i_min: float = _p(0.0,
                     "Lower coil current limit, A.")
    #: 8 A: upper current limit (Sec. 4: currents limited to 0 - 8 A).
    i_max: float = _p(8.0,
                     "Upper coil current limit, A.")

    # --- plate bending (twist) mode --------------------------------------------
    #: True: include the lightly damped plate vibration of Remark 9.
    bend_enabled: bool = _p(True,
                           "Include the lightly damped plate bending (twist) mode.")
    #: 954 rad/s: structural (zero-current) frequency of the mode. At hover at
    #: 2 mm the magnets' negative stiffness (~4.5e4 N/m on the mode) lowers it
    #: to the 942 rad/s of Remark 9 / Sec. 4.2 seen by the controllers.
    bend_omega: float = _p(954.0,
                          "Structural frequency of the bending mode, rad/s.")
    #: 0.015 (-): damping ratio of an aluminium plate mode (structural damping
    #: is ~1-2 %), lightly damped so it rings for ~10 periods.
    bend_zeta: float = _p(0.015,
                         "Damping ratio of the bending mode, -.")
    #: 2.0 kg: modal mass of the shape (unit twist at the magnet corners):
    #: twist part m <x^2><y^2>/(l_fx l_fy)^2 = 1.96 kg with <x^2> = J_y/m,
    #: <y^2> = J_x/m of Table 2, plus BEND_MIX^2 * 0.97 m = 0.05 kg of the
    #: bending admixture (uniform plate). Modal stiffness 2.0*954^2 = 1.8e6 N/m:
    #: ~0.6 um deflection per N at one magnet, ringing of a few um for force
    #: steps of a few N.
    bend_mass: float = _p(2.0,
                         "Modal mass of the bending mode, kg.")
    #: (-1.1, 0.9, 0.9, -1.1) (-): mode shape at the magnet corners: twist
    #: sign(x y) plus BEND_MIX (-0.1) of the bending shape (1 at the magnets).
    #: Generalised force of the mode is -sum_j U_j * bend_shape_f[j].
    bend_shape_f: tuple = _p(tuple(round(s + BEND_MIX, 4) for s in SADDLE),
                            "Mode shape at the magnet corners 1..4, -.")
    #: (-0.9153, 0.9057, 0.9057, -0.9153) (-): mode shape at the sensor corners:
    #: the bilinear twist at (+-l_dx, +-l_dy) (0.9105) plus BEND_MIX * 0.048
    #: of the bending shape; the sensors see an almost pure saddle.
    bend_shape_d: tuple = _p(tuple(round(s * _SENSOR_TWIST + BEND_MIX * _SENSOR_BEND, 4)
                                for s in SADDLE),
                            "Mode shape at the sensor corners 1..4, -.")

    # --- gap sensors ------------------------------------------------------------
    #: 1e-6 m: white Gaussian noise of the inductive sensors (um level).
    noise_std: float = _p(1.0e-6,
                         "Standard deviation of the white sensor noise, m.")
    #: 0.5e-6 m: quantisation step of the sensor reading (ADC resolution).
    quant: float = _p(0.5e-6,
                     "Quantisation step of the sensor readings, m (0: none).")

    # --- mechanical stops -------------------------------------------------------
    #: 5.5e-3 m: the plate rests on four screws that keep the magnet gaps
    #: h_j <= 5.5 mm (Sec. 4: gaps limited to 0.8 - 5.5 mm, rest at ~5.5 mm).
    #: The screws sit under the magnet corners (x_j, y_j).
    h_rest: float = _p(REST_GAP,
                      "Gap at which the plate rests on the screws, m.")
    #: 2e7 N/m: screw contact stiffness per corner (stiff: 0.6 um sag under the
    #: plate weight; contact frequency ~6.4e3 rad/s, still resolved by RK4 at
    #: 32 kHz).
    k_stop: float = _p(2.0e7,
                      "Screw contact stiffness per corner, N/m.")
    #: 2000 N s/m: screw contact damping per corner (damping ratio ~0.3 of the
    #: contact modes, the plate comes to rest after a bounce).
    c_stop: float = _p(2000.0,
                      "Screw contact damping per corner, N s/m.")
    #: 5e7 N/m: stiffness of the contact with the magnet faces (h_j < 0); the
    #: magnetic force is evaluated at max(h, 0) so it stays finite.
    k_face: float = _p(5.0e7,
                      "Magnet-face contact stiffness (h < 0), N/m.")
    #: 3000 N s/m: damping of the magnet-face contact.
    c_face: float = _p(3000.0,
                      "Magnet-face contact damping, N s/m.")

    # ------------------------------------------------------------------------
    def __post_init__(self):
        for name in _TUPLE4:
            val = getattr(self, name)
            try:
                tup = tuple(float(v) for v in val)
            except TypeError:
                raise ValueError(f"{name} must be a sequence of 4 numbers, got {val!r}") from None
            if len(tup) != 4:
                raise ValueError(f"{name} must have 4 entries (magnets/sensors 1..4), got {len(tup)}")
            object.__setattr__(self, name, tup)
        for f in fields(self):
            val = getattr(self, f.name)
            if f.name == "bend_enabled":
                if not isinstance(val, (bool, int)):
                    raise ValueError(f"bend_enabled must be a bool, got {val!r}")
                object.__setattr__(self, f.name, bool(val))
                continue
            vals = val if f.name in _TUPLE4 else (val,)
            for v in vals:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ValueError(f"{f.name} must be finite numbers, got {val!r}")
            if f.name not in _TUPLE4:
                object.__setattr__(self, f.name, float(val))
        positive = ("m", "Jx", "Jy", "ldx", "ldy", "lfx", "lfy", "tau_i", "bend_omega",
                    "bend_mass", "h_rest")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        nonneg = ("g", "f_sat", "bend_zeta", "noise_std", "quant", "k_stop", "c_stop",
                  "k_face", "c_face", "i_min")
        for name in nonneg:
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("m_err", "Jx_err", "Jy_err"):
            if getattr(self, name) <= -1.0:
                raise ValueError(f"{name} must be > -1 (relative error), got {getattr(self, name)}")
        if any(e <= -1.0 for e in self.d_err):
            raise ValueError(f"d_err entries must be > -1 (relative error), got {self.d_err}")
        if self.i_max <= self.i_min:
            raise ValueError(f"i_max ({self.i_max}) must exceed i_min ({self.i_min})")
        if any(d <= 0.0 for d in self.d0) or any(d <= 0.0 for d in self.d1):
            raise ValueError("d0 and d1 must be > 0 (d_j(h) > 0 for h >= 0)")
        if self.bend_enabled and all(abs(v) < 1e-12 for v in self.bend_shape_f):
            raise ValueError("bend_shape_f must not be all zero when the bending mode is enabled")

    # --- true values used by the plant ----------------------------------------
    @property
    def m_true(self) -> float:
        """True plate mass, kg."""
        return self.m * (1.0 + self.m_err)

    @property
    def Jx_true(self) -> float:
        """True moment of inertia about x_b, kg m^2."""
        return self.Jx * (1.0 + self.Jx_err)

    @property
    def Jy_true(self) -> float:
        """True moment of inertia about y_b, kg m^2."""
        return self.Jy * (1.0 + self.Jy_err)

    @property
    def d0_true(self) -> tuple:
        """True offsets d0_j (1 + e_j), A/sqrt(N)."""
        return tuple(d * (1.0 + e) for d, e in zip(self.d0, self.d_err))

    @property
    def d1_true(self) -> tuple:
        """True slopes d1_j (1 + e_j), A/(sqrt(N) m)."""
        return tuple(d * (1.0 + e) for d, e in zip(self.d1, self.d_err))

    # --- documentation ---------------------------------------------------------
    @classmethod
    def doc(cls, name: str) -> str:
        """The one-line description of a parameter, with its unit (plate_sim's truth.<name>).

        Parameters
        ----------
        name : str
            A field name.

        Returns
        -------
        str

        Raises
        ------
        ValueError
            For a name that is not a field.
        """
        for f in fields(cls):
            if f.name == name:
                return f.metadata["doc"]
        raise ValueError(f"unknown truth parameter {name!r}")

    # --- construction / serialisation -------------------------------------------
    @classmethod
    def ideal(cls, **overrides) -> "TruthParameters":
        """Truth equal to the controllers' model but for the current loop's lag and the contacts.

        No model error, rigid plate, no saturation, noise-free unquantised sensors; the contacts and
        the first-order current loop (``tau_i``) are kept.

        Parameters
        ----------
        **overrides
            Fields to set otherwise (as :meth:`from_dict`).

        Returns
        -------
        TruthParameters
        """
        base = dict(m_err=0.0, Jx_err=0.0, Jy_err=0.0, d_err=(0.0, 0.0, 0.0, 0.0),
                    f_sat=0.0, bend_enabled=False, noise_std=0.0, quant=0.0)
        base.update(overrides)
        return cls.from_dict(base)

    @classmethod
    def from_dict(cls, d) -> "TruthParameters":
        """Build from a mapping; missing keys keep their defaults.

        Parameters
        ----------
        d : mapping or None
            Field values by name; None: all defaults.

        Returns
        -------
        TruthParameters

        Raises
        ------
        ValueError
            For unknown keys, naming them (typos must not be ignored), or invalid values.
        """
        if d is None:
            return cls()
        if not hasattr(d, "keys"):
            raise ValueError(f"truth parameters must be a mapping, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k) for k in d.keys() if k not in known)
        if unknown:
            raise ValueError(f"unknown truth parameter(s): {', '.join(unknown)}")
        return cls(**dict(d))

    def to_dict(self) -> dict:
        """Plain dict (tuples as lists), round-trips through :meth:`from_dict`.

        Returns
        -------
        dict
        """
        out = {}
        for f in fields(self):
            val = getattr(self, f.name)
            out[f.name] = list(val) if isinstance(val, tuple) else val
        return out
