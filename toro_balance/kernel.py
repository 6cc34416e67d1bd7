"""The compiled tick: ``_native/tick.c`` loaded with ctypes, and its workspaces.

When the library was built at install time, C runs:
- the balancer's arithmetic after the plant queries (robot quantities in CoM
  coordinates, impedances, null-space torque, QP assembly, torque mapping;
  :class:`TickWorkspace`);
- the base estimation of section 4.2 (:class:`EstimatorWorkspace`);
- the robot's kinematics and mass matrix on the joint tree read from Drake's model
  (:class:`TreeKinematics`: the end effectors relative to the base for the estimator,
  their world poses and Jacobians, the mass matrix and the CoM for the balancer, and
  the feed-forward's bias terms C(q, v) v and Jdot v by Newton-Euler; tested against
  Drake's queries);
- the feed-forward's damped pseudo-inverse (36) (:class:`DampedPinv`);
- the wrench QP (26)-(33), by a dual active-set solver (:class:`DenseQp`, the QP back
  end ``native``; tested against DAQP on random QPs).

A :class:`Program` runs a fixed sequence of these steps (and copies between buffers)
in one call: per tick, the estimator's output is one program, the balancer's plant
queries with stage 1 another, and stage 2 with the QP and the torque mapping a third
(a call from Python costs more than most steps).

The numpy modules remain the reference, and ``tests/test_kernel.py`` checks that both
give the same QPs, torques and estimates. Without a C compiler at install time, or
with ``kernel: numpy`` in the balancer's or estimator's configuration, the numpy path
runs. :func:`status` says which is available and why.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.multibody.tree import BodyIndex

from ._native.build import LIBRARY, SOURCE, source_hash
from .core.contact import ROWS_PER_CONTACT
from .signals import ReferenceLayout

_NDIM, _NSCAL = 6, 2


def _buffer_sizes(nv: int, n: int, k: int, nkeep: int) -> dict[str, tuple[int, ...]]:
    """Shape of every workspace buffer, by the names the library reports."""
    m, nr = 6 * k, ROWS_PER_CONTACT * k + nkeep
    return {
        "M_D": (nv, nv),
        "J_D": (m, nv),
        "v": (nv,),
        "p_WC": (3,),
        "p_WE": (k, 3),
        "R_WE": (k, 3, 3),
        "R_WB": (3, 3),
        "w_WB": (3,),
        "q_j": (n,),
        "v_j": (n,),
        "ref": (ReferenceLayout(k).size,),
        "qb": (k, 6),
        "qi": (k, 6),
        "ub_c": (ROWS_PER_CONTACT * k,),
        "w": (k, 6),
        "ff1": (6,),
        "ff2": (m,),
        "K_c": (3,),
        "D_c": (3,),
        "L_c": (3,),
        "B_c": (3,),
        "K": (k, 3),
        "D": (k, 3),
        "L": (k, 3),
        "B": (k, 3),
        "Q_c": (6,),
        "C": (k, ROWS_PER_CONTACT, 6),
        "mg": (6,),
        "q0": (n,),
        "K_null": (n,),
        "D_null": (n,),
        "tau_max": (n,),
        "tau_max_rows": (n,),
        "J": (m, n),
        "M22": (n, n),
        "J_bc": (3, n),
        "V_WE": (k, 6),
        "v_WC": (3,),
        "G": (6, m),
        "F_c_imp": (6,),
        "targets": (m,),
        "R_c_des": (3, 3),
        "R_des": (k, 3, 3),
        "W_c": (6,),
        "tau_null": (n,),
        "H": (m, m),
        "g": (m,),
        "A": (nr, m),
        "lb": (nr,),
        "ub": (nr,),
        "x_shift": (m,),
        "g_s": (m,),
        "lo": (nr,),
        "hi": (nr,),
        "F": (m,),
        "tau": (n,),
        "F_local": (m,),
        "res": (4,),
        "work_n": (n,),
        "work_m": (m,),
        "work_nm": (n, m + 1),
        "work_mm": (m, m),
        "work_nn": (n, n),
    }


class _QpArgs(ctypes.Structure):
    """``tb_qp_args`` of ``tick.c``."""

    _fields_ = [
        ("n", ctypes.c_int),
        ("m", ctypes.c_int),
        ("max_iter", ctypes.c_int),
        ("status", ctypes.c_int),
        ("iters", ctypes.c_int),
        ("tol", ctypes.c_double),
        *((name, ctypes.c_void_p) for name in ("H", "g", "A", "lo", "hi", "x", "work")),
        ("active", ctypes.c_void_p),
    ]


class _Op(ctypes.Structure):
    """One step of a kernel program (``tb_op``)."""

    _fields_ = [
        ("op", ctypes.c_int),
        ("stop", ctypes.c_int),
        ("i", ctypes.c_int * 4),
        ("d", ctypes.c_double * 2),
        ("p", ctypes.c_void_p * 16),
    ]


# The program ops of tick.c, in its enum's order.
_OPS = (
    "copy",
    "gather",
    "scatter",
    "mul",
    "add_finite",
    "tree",
    "world",
    "com",
    "mass",
    "stage1",
    "stage2",
    "post",
    "qp",
    "estimate",
    "finite",
)


class _Library:
    """The loaded library and its buffer layout."""

    def __init__(self, path: Path) -> None:
        lib = ctypes.CDLL(str(path))
        for name in ("tb_buffer_name", "tb_int_name", "tb_source_hash"):
            getattr(lib, name).restype = ctypes.c_char_p
        lib.tb_buffer_name.argtypes = [ctypes.c_int]
        lib.tb_int_name.argtypes = [ctypes.c_int]
        self.buffers = [lib.tb_buffer_name(i).decode() for i in range(lib.tb_num_buffers())]
        self.ints = [lib.tb_int_name(i).decode() for i in range(lib.tb_num_ints())]
        self.source_hash = lib.tb_source_hash().decode()

        class Workspace(ctypes.Structure):
            _fields_ = [
                ("dim", ctypes.c_int * _NDIM),
                ("scal", ctypes.c_double * _NSCAL),
                ("ibuf", ctypes.c_void_p * len(self.ints)),
                ("buf", ctypes.c_void_p * len(self.buffers)),
            ]

        if ctypes.sizeof(Workspace) != lib.tb_struct_size():
            raise OSError("the library's workspace layout differs from kernel.py's")
        self.Workspace = Workspace
        for name in ("tb_stage1", "tb_stage2", "tb_post"):
            fn = getattr(lib, name)
            fn.argtypes = [ctypes.c_void_p]
            fn.restype = ctypes.c_int
        self.stage1, self.stage2, self.post = lib.tb_stage1, lib.tb_stage2, lib.tb_post
        lib.tb_estimate.argtypes = [ctypes.c_int, ctypes.c_double] + [ctypes.c_void_p] * 10
        lib.tb_estimate.restype = ctypes.c_int
        self.estimate = lib.tb_estimate
        lib.tb_pinv_factor.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_void_p]
        lib.tb_pinv_factor.argtypes += [ctypes.c_double, ctypes.c_void_p]
        lib.tb_pinv_factor.restype = ctypes.c_int
        for name in ("tb_pinv_apply", "tb_pinv_apply_t"):
            getattr(lib, name).argtypes = [ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 5
            getattr(lib, name).restype = None
        self.pinv_factor, self.pinv_apply = lib.tb_pinv_factor, lib.tb_pinv_apply
        self.pinv_apply_t = lib.tb_pinv_apply_t
        lib.tb_tree_kinematics.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * 8
        lib.tb_tree_kinematics.argtypes += [ctypes.c_int] + [ctypes.c_void_p] * 7
        lib.tb_tree_kinematics.restype = None
        self.tree_kinematics = lib.tb_tree_kinematics
        lib.tb_tree_world.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        lib.tb_tree_world.argtypes += [ctypes.c_void_p] * 6 + [ctypes.c_int] * 2
        lib.tb_tree_world.argtypes += [ctypes.c_void_p] * 3
        lib.tb_tree_world.restype = None
        self.tree_world = lib.tb_tree_world
        lib.tb_com_from_mass_matrix.argtypes = [ctypes.c_int] * 2 + [ctypes.c_void_p] * 3
        lib.tb_com_from_mass_matrix.restype = None
        self.com_from_mass_matrix = lib.tb_com_from_mass_matrix
        lib.tb_mass_matrix.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * 7
        lib.tb_mass_matrix.argtypes += [ctypes.c_int] * 2 + [ctypes.c_void_p] * 2
        lib.tb_mass_matrix.restype = None
        self.mass_matrix = lib.tb_mass_matrix
        lib.tb_bias.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * 6 + [ctypes.c_int] * 2
        lib.tb_bias.argtypes += [ctypes.c_void_p, ctypes.c_int] + [ctypes.c_void_p] * 5
        lib.tb_bias.restype = None
        self.bias = lib.tb_bias
        lib.tb_qp_work_size.argtypes = [ctypes.c_int]
        lib.tb_qp_work_size.restype = ctypes.c_int
        self.qp_work_size = lib.tb_qp_work_size
        lib.tb_qp_args_size.restype = ctypes.c_int
        if ctypes.sizeof(_QpArgs) != lib.tb_qp_args_size():
            raise OSError("the library's QP argument layout differs from kernel.py's")
        lib.tb_qp_solve_args.argtypes = [ctypes.c_void_p]
        lib.tb_qp_solve_args.restype = ctypes.c_int
        self.qp_solve_args = lib.tb_qp_solve_args
        lib.tb_op_size.restype = ctypes.c_int
        if ctypes.sizeof(_Op) != lib.tb_op_size():
            raise OSError("the library's program layout differs from kernel.py's")
        lib.tb_run.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
        lib.tb_run.restype = ctypes.c_int
        self.run = lib.tb_run
        self.lib = lib


_LIB: _Library | None = None
_STATUS = ""


def _load() -> _Library | None:
    global _LIB, _STATUS
    if _LIB is not None or _STATUS:
        return _LIB
    path = SOURCE.parent / LIBRARY
    if not path.exists():
        _STATUS = (
            "numpy: the compiled kernel is not built (no C compiler at install time; "
            "`python -m toro_balance._native.build` builds it in a checkout)"
        )
        return None
    try:
        lib = _Library(path)
    except (OSError, AttributeError) as e:
        _STATUS = f"numpy: {path} could not be loaded ({e})"
        return None
    expected = set(_buffer_sizes(1, 1, 1, 0))
    if set(lib.buffers) != expected or lib.ints != ["jv", "keep", "servo"]:
        _STATUS = f"numpy: {path} has another buffer layout than kernel.py"
        return None
    if SOURCE.exists() and lib.source_hash != source_hash():
        _STATUS = (
            f"numpy: {path} was built from another tick.c (rebuild: "
            "`python -m toro_balance._native.build` or reinstall)"
        )
        return None
    _LIB = lib
    _STATUS = f"native: {path}"
    return lib


def available() -> bool:
    """Whether the compiled kernel can be used."""
    return _load() is not None


def status() -> str:
    """``"native: <library>"`` or ``"numpy: <why the kernel is not used>"``."""
    _load()
    return _STATUS


class Step:
    """One op of a :class:`Program`: ``op`` (one of tick.c's program ops), its int,
    double and pointer arguments in the order of the C function's parameters, the
    objects whose memory the pointers address (kept alive with the program), and
    whether the program ends when the op returns nonzero."""

    __slots__ = ("op", "ints", "doubles", "ptrs", "keep", "stop")

    def __init__(
        self,
        op: str,
        ints: tuple[int, ...] | list[int] = (),
        doubles: tuple[float, ...] | list[float] = (),
        ptrs: tuple[int, ...] | list[int] = (),
        keep: tuple[Any, ...] = (),
        stop: bool = False,
    ) -> None:
        if op not in _OPS or len(ints) > 4 or len(doubles) > 2 or len(ptrs) > 16:
            raise ValueError(f"kernel program: bad op {op!r}")
        self.op, self.ints, self.doubles, self.ptrs = op, list(ints), list(doubles), list(ptrs)
        self.keep, self.stop = keep, stop


def _vector(a: np.ndarray, n: int | None = None) -> int:
    """The address of a contiguous float64 vector (of ``n`` entries when given)."""
    if a.dtype != np.float64 or not a.flags.c_contiguous or (n is not None and a.size != n):
        raise ValueError(f"kernel program: need a contiguous float64 vector ({a.size} entries)")
    return a.ctypes.data


def copy_step(src: np.ndarray, dst: np.ndarray) -> Step:
    """dst[:] = src (contiguous float64, as many entries)."""
    return Step("copy", [dst.size], ptrs=[_vector(src, dst.size), _vector(dst)], keep=(src, dst))


def _indexed(op: str, idx: np.ndarray, src: np.ndarray, dst: np.ndarray) -> Step:
    """gather (dst[j] = src[idx[j]]) or scatter (dst[idx[j]] = src[j]), checked: one
    index per entry of the short side, each inside the long side."""
    ix = np.ascontiguousarray(idx, dtype=np.int32)
    short, long_ = (dst, src) if op == "gather" else (src, dst)
    if ix.size != short.size or (ix.size and (ix.min() < 0 or ix.max() >= long_.size)):
        raise ValueError(f"kernel program: {op} indices do not fit the vectors")
    ptrs = [ix.ctypes.data, _vector(src), _vector(dst)]
    return Step(op, [ix.size], ptrs=ptrs, keep=(ix, src, dst))


def gather_step(idx: np.ndarray, src: np.ndarray, dst: np.ndarray) -> Step:
    """dst[j] = src[idx[j]]."""
    return _indexed("gather", idx, src, dst)


def scatter_step(idx: np.ndarray, src: np.ndarray, dst: np.ndarray) -> Step:
    """dst[idx[j]] = src[j]."""
    return _indexed("scatter", idx, src, dst)


def mul_step(a: np.ndarray, b: np.ndarray, dst: np.ndarray) -> Step:
    """dst = a * b (entrywise)."""
    n = dst.size
    return Step("mul", [n], ptrs=[_vector(a, n), _vector(b, n), _vector(dst)], keep=(a, b, dst))


def add_finite_step(a: np.ndarray, b: np.ndarray, dst: np.ndarray) -> Step:
    """dst = a + b; the program stops (status 1) if an entry is not finite."""
    n = dst.size
    ptrs = [_vector(a, n), _vector(b, n), _vector(dst)]
    return Step("add_finite", [n], ptrs=ptrs, keep=(a, b, dst), stop=True)


def finite_step(a: np.ndarray) -> Step:
    """Whether every entry of ``a`` is finite; the program stops (status 1) if not."""
    return Step("finite", [a.size], ptrs=[_vector(a)], keep=(a,), stop=True)


class Program:
    """A fixed sequence of kernel steps run in one call (``tb_run``): each crossing
    from Python into the library costs more than most of the steps themselves.

    The steps address buffers by pointer, so build a program after the buffers are
    final (``use_buffers`` and the like). :meth:`run` returns ``size`` when every step
    ran, else the index of the step that stopped it; ``status`` holds each step's return
    value, ``seconds`` its wall time (both valid up to the step that stopped).
    """

    def __init__(self, steps: list[Step]) -> None:
        lib = _load()
        if lib is None:
            raise RuntimeError(status())
        n = len(steps)
        self._ops = (_Op * n)()
        for o, st in zip(self._ops, steps, strict=True):
            o.op, o.stop = _OPS.index(st.op), int(st.stop)
            for j, v in enumerate(st.ints):
                o.i[j] = int(v)
            for j, d in enumerate(st.doubles):
                o.d[j] = float(d)
            for j, ptr in enumerate(st.ptrs):
                o.p[j] = int(ptr)
        self.names = [st.op for st in steps]
        self.status = np.zeros(n, dtype=np.int32)
        self.seconds = np.zeros(n)
        self._keep = [st.keep for st in steps]
        self._fn = lib.run
        self._args = (
            ctypes.addressof(self._ops),
            n,
            self.status.ctypes.data,
            self.seconds.ctypes.data,
        )
        self.size = n

    def run(self) -> int:
        """Run the steps: ``size``, or the index of the step that stopped."""
        return int(self._fn(*self._args))


class TickWorkspace:
    """Persistent buffers for one robot and contact layout, shared with the C code.

    ``b`` holds a numpy view of every buffer by name (``ws.b["M_D"]``...). The plant
    queries and the reference are written into them; :meth:`stage1`, :meth:`stage2`
    and :meth:`post` run the C stages in place.
    """

    def __init__(
        self,
        nv: int,
        n: int,
        k: int,
        vs: int,
        joint_v: np.ndarray,
        keep: np.ndarray,
        servo: np.ndarray,
        mass: float,
        rho: float,
    ) -> None:
        lib = _load()
        if lib is None:
            raise RuntimeError(status())
        self._lib = lib
        keep_idx = np.flatnonzero(keep).astype(np.int32)
        sizes = _buffer_sizes(nv, n, k, len(keep_idx))
        self.b: dict[str, np.ndarray] = {
            name: np.zeros(sizes[name], dtype=np.float64) for name in lib.buffers
        }
        self._ints = [
            np.ascontiguousarray(joint_v, dtype=np.int32),
            keep_idx if keep_idx.size else np.zeros(1, dtype=np.int32),
            np.ascontiguousarray(servo, dtype=np.int32),
        ]
        ws = lib.Workspace()
        nrows = ROWS_PER_CONTACT * k + len(keep_idx)
        for i, d in enumerate((nv, n, k, vs, len(keep_idx), nrows)):
            ws.dim[i] = d
        ws.scal[0], ws.scal[1] = mass, rho
        for i, a in enumerate(self._ints):
            ws.ibuf[i] = a.ctypes.data
        for i, name in enumerate(lib.buffers):
            ws.buf[i] = self.b[name].ctypes.data
        self._ws = ws
        self._ptr = ctypes.addressof(ws)

    def set(self, **values: Any) -> None:
        """Copy constants into their buffers (shapes as in the buffer table)."""
        for name, value in values.items():
            self.b[name][...] = np.reshape(np.asarray(value, dtype=np.float64), self.b[name].shape)

    def stage1(self) -> bool:
        """Kinematics (10)-(12) and impedances (19)/(20). True when the reference moves
        (a nonzero desired velocity or acceleration: the feed-forward is needed)."""
        return bool(self._lib.stage1(self._ptr))

    def stage2(self) -> bool:
        """W_c, the null-space torque and the QP. False if M22 or Lambda is not positive
        definite (the caller falls back to the numpy path)."""
        return self._lib.stage2(self._ptr) == 0

    def post(self) -> None:
        """Torques, clamping and residuals for the wrench in ``b["F"]``."""
        self._lib.post(self._ptr)

    def step(self, stage: str) -> Step:
        """``stage1``, ``stage2`` (stopping on failure) or ``post`` as a program step."""
        return Step(stage, ptrs=[self._ptr], keep=(self,), stop=stage == "stage2")


class EstimatorWorkspace:
    """Buffers of the compiled base estimation (section 4.2) for ``k`` end effectors.

    Fill ``alpha`` (k,), ``R_WE`` (k, 3, 3), ``p_WE`` (k, 3), ``R_BE``, ``p_BE``, ``w_BE``,
    ``v_BE`` and ``imu`` (quat_WI, w_I); :meth:`estimate` leaves ``out`` = (quat_WB,
    p_WB, w_WB, v_WB, R_WB flattened).
    """

    def __init__(self, k: int, alpha_imu: float, R_BI: np.ndarray) -> None:
        lib = _load()
        if lib is None:
            raise RuntimeError(status())
        self._fn = lib.estimate
        self.k, self.alpha_imu = k, float(alpha_imu)
        self.alpha = np.zeros(k)
        self.R_WE = np.zeros((k, 3, 3))
        self.p_WE = np.zeros((k, 3))
        self.R_BE = np.zeros((k, 3, 3))
        self.p_BE = np.zeros((k, 3))
        self.w_BE = np.zeros((k, 3))
        self.v_BE = np.zeros((k, 3))
        self.imu = np.zeros(7)
        self.R_BI = np.ascontiguousarray(R_BI, dtype=np.float64).copy()
        self.out = np.zeros(22)
        self._args = [
            a.ctypes.data
            for a in (
                self.alpha,
                self.R_WE,
                self.p_WE,
                self.R_BE,
                self.p_BE,
                self.w_BE,
                self.v_BE,
                self.imu,
                self.R_BI,
                self.out,
            )
        ]

    def estimate(self) -> bool:
        """True on success; False when no weight is positive or the orientations cancel
        (the numpy path then decides)."""
        return self._fn(self.k, self.alpha_imu, *self._args) == 0

    def step(self) -> Step:
        """:meth:`estimate` as a program step (stopping on failure)."""
        return Step("estimate", [self.k], [self.alpha_imu], self._args, keep=(self,), stop=True)


def _check(a: np.ndarray, shape: tuple[int, ...]) -> None:
    """A buffer the C code writes through a raw pointer: the shape and layout it
    expects, or a ValueError (never memory written out of bounds)."""
    if a.shape != shape or a.dtype != np.float64 or not a.flags.c_contiguous:
        raise ValueError(f"kernel buffer: need C-contiguous float64 {shape}, got {a.shape}")


def _pose12(X: Any) -> np.ndarray:
    """A RigidTransform as 12 numbers: R row-major, then p."""
    return np.concatenate((X.rotation().matrix().ravel(), X.translation()))


class TreeKinematics:
    """Kinematics of end-effector frames on the joint tree below a floating base, read
    once from Drake's model (joint frames, axes, weld poses), in compiled calls:

    - :meth:`compute`: the frames' poses and velocities relative to the base, expressed
      in the base frame, from the joints' ``q`` and ``qd`` alone (what
      ``BaseStateEstimator`` asks Drake for with the base at the identity and at rest);
    - :meth:`world`: for the base pose in ``base``, the frames in world and their
      spatial-velocity Jacobians in Drake's layout (the balancer's queries);
    - :meth:`com`: the CoM of the bodies moving with the base, from the mass matrix.

    ``q_index[j]`` / ``v_index[j]``: where the plant's q / v entry of a 1-DoF joint sits
    in the ``q`` / ``qd`` vectors. Raises ``ValueError`` when a joint on a path from the
    base to a frame is neither revolute nor welded, or a frame is not below the base
    (the caller then asks Drake). ``tests/test_kernel.py`` compares all three with
    Drake's queries.
    """

    def __init__(
        self,
        plant: Any,
        base: Any,
        frames: list[Any],
        q_index: dict[int, int],
        v_index: dict[int, int],
        mass_matrix: bool = False,
    ) -> None:
        lib = _load()
        if lib is None:
            raise RuntimeError(status())
        self._fn = lib.tree_kinematics
        self._world_fn = lib.tree_world
        self._com_fn = lib.com_from_mass_matrix
        self._mass_fn = lib.mass_matrix
        self._bias_fn = lib.bias
        parent_joint = {}
        for j in plant.GetJointIndices():
            joint = plant.get_joint(j)
            parent_joint[int(joint.child_body().index())] = joint
        order: list[Any] = []  # joints, parents first
        slot: dict[int, int] = {}  # joint index -> position in order

        def path_up(body: Any) -> tuple[list[Any], bool]:
            """The joints from ``body`` up towards the base, and whether they reach it;
            joints not yet in ``order`` are added to it, parents first."""
            path = []
            while body.index() != base.index() and int(body.index()) in parent_joint:
                path.append(parent_joint[int(body.index())])
                body = path[-1].parent_body()
            below = body.index() == base.index()
            for joint in reversed(path if below else []):
                if int(joint.index()) not in slot:
                    slot[int(joint.index())] = len(order)
                    order.append(joint)
            return path, below

        bodies = []
        for frame in frames:
            path, below = path_up(frame.body())
            if not below:
                raise ValueError(f"frame '{frame.name()}' is not below the base")
            if not path:
                raise ValueError(f"frame '{frame.name()}' is on the base itself")
            bodies.append(slot[int(path[0].index())])
        if mass_matrix:  # every body moving with the base, not only the frames' paths
            for i in range(plant.num_bodies()):
                path_up(plant.get_body(BodyIndex(i)))  # (the world, or welded to it: none)
        nj = len(order)
        self.parent = np.full(nj, -1, dtype=np.int32)
        self.qi = np.full(nj, -1, dtype=np.int32)
        self.vi = np.full(nj, -1, dtype=np.int32)
        self.vcol = np.full(nj, -1, dtype=np.int32)  # the joint's column in the plant's v
        self.X_PF = np.zeros((nj, 12))
        self.X_MC = np.zeros((nj, 12))
        self.axis = np.zeros((nj, 3))
        for j, joint in enumerate(order):
            up = parent_joint.get(int(joint.parent_body().index()))
            if joint.parent_body().index() != base.index():
                self.parent[j] = slot[int(up.index())]
            X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            kind = joint.type_name()
            if kind == "weld":
                X_PF = X_PF @ joint.X_FM()
            elif kind == "revolute":
                if joint.position_start() not in q_index or joint.velocity_start() not in v_index:
                    raise ValueError(f"joint '{joint.name()}' has no entry in q / qd")
                self.qi[j] = q_index[joint.position_start()]
                self.vi[j] = v_index[joint.velocity_start()]
                self.vcol[j] = joint.velocity_start()
                self.axis[j] = joint.revolute_axis()
            else:
                raise ValueError(f"joint '{joint.name()}' is {kind} (revolute or weld only)")
            self.X_PF[j] = _pose12(X_PF)
            self.X_MC[j] = _pose12(joint.frame_on_child().GetFixedPoseInBodyFrame().inverse())
        # The bodies whose inertias the mass matrix reads (base first); None without it.
        self._inertia_bodies: list[Any] | None = None
        if mass_matrix:
            covered = sorted(int(c) for c in self.vcol if c >= 0)
            vs = base.floating_velocities_start_in_v()
            others = [i for i in range(plant.num_velocities()) if not vs <= i < vs + 6]
            if covered != others:
                raise ValueError("the joint tree does not carry every velocity of the plant")
            self._inertia_bodies = [base] + [joint.child_body() for joint in order]
            self.inertia = np.zeros((nj + 1, 10))
            self.reflected = np.zeros(nj)
            for idx in plant.GetJointActuatorIndices():
                act = plant.get_joint_actuator(idx)
                j = slot.get(int(act.joint().index()))
                if j is not None:
                    self.reflected[j] += act.default_reflected_inertia()
            self._cwork = np.zeros(13 * (nj + 1))
        k = len(frames)
        self.k = k
        self.body = np.array(bodies, dtype=np.int32)
        self.X_CE = np.array([_pose12(f.GetFixedPoseInBodyFrame()) for f in frames])
        self.q = np.zeros(len(q_index))
        self.qd = np.zeros(len(v_index))
        self.R_BE = np.zeros((k, 3, 3))
        self.p_BE = np.zeros((k, 3))
        self.w_BE = np.zeros((k, 3))
        self.v_BE = np.zeros((k, 3))
        self._work = np.zeros(24 * nj)  # TREE_STRIDE per joint (tick.c)
        self._nj = nj
        self.base = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # (quat_WB, p_WB)
        self.R_WB = np.eye(3)
        self.p_WB = np.zeros(3)
        arrays = (self.parent, self.qi, self.vi, self.X_PF, self.X_MC, self.axis, self.q, self.qd)
        self._args1 = [a.ctypes.data for a in arrays]
        outs = (self.body, self.X_CE, self._work, self.R_BE, self.p_BE, self.w_BE, self.v_BE)
        self._args2 = [a.ctypes.data for a in outs]

    def compute(self) -> None:
        """From ``q``, ``qd`` into ``R_BE``, ``p_BE``, ``w_BE``, ``v_BE``."""
        self._fn(self._nj, *self._args1, self.k, *self._args2)

    def compute_step(self, q: np.ndarray | None = None, qd: np.ndarray | None = None) -> Step:
        """:meth:`compute` as a program step, reading q and qd from these vectors when
        given (else from ``q``, ``qd``)."""
        a1 = list(self._args1)
        if q is not None:
            a1[6] = _vector(q, self.q.size)
        if qd is not None:
            a1[7] = _vector(qd, self.qd.size)
        return Step("tree", [self._nj, self.k], ptrs=a1 + self._args2, keep=(self, q, qd))

    def world_step(self) -> Step:
        """:meth:`world` as a program step."""
        w2 = self._wargs2
        ptrs = [*self._wargs1, *w2[0:6], *w2[8:11]]
        return Step("world", [self.k, w2[6], w2[7]], ptrs=ptrs, keep=(self,))

    def mass_step(self) -> Step:
        """:meth:`mass_matrix` as a program step."""
        m = self._margs
        return Step("mass", [m[0], m[8], m[9]], ptrs=[*m[1:8], *m[10:12]], keep=(self,))

    def com_step(self) -> Step:
        """:meth:`com` as a program step."""
        c = self._cargs
        return Step("com", c[0:2], ptrs=c[2:5], keep=(self,))

    def world(self) -> None:
        """After :meth:`compute`: for the base pose in ``base`` (quat_WB (w, x, y, z),
        p_WB), ``R_WB``, ``p_WB``, ``R_WE``, ``p_WE`` and the Jacobian ``J`` (Drake's
        ``CalcJacobianSpatialVelocity`` layout, with respect to v; buffers set by
        :meth:`use_world_buffers`)."""
        self._world_fn(*self._wargs1, self.k, *self._wargs2)

    def use_world_buffers(
        self, R_WE: np.ndarray, p_WE: np.ndarray, J: np.ndarray, base_velocity_start: int
    ) -> None:
        """Where :meth:`world` writes (C-contiguous float64: (k, 3, 3), (k, 3), (6k, nv));
        ``base_velocity_start``: the base's first entry of v (w_WB, then v_WB)."""
        k = self.k
        _check(R_WE, (k, 3, 3))
        _check(p_WE, (k, 3))
        _check(J, (6 * k, J.shape[1]))
        self.R_WE, self.p_WE, self.J = R_WE, p_WE, J
        nv = J.shape[1]
        wargs = (self.parent, self.qi, self.vcol, self._work)
        self._wargs1 = [a.ctypes.data for a in wargs]
        self._wargs2 = [
            *(a.ctypes.data for a in (self.body, self.R_BE, self.p_BE, self.base)),
            *(a.ctypes.data for a in (self.R_WB, self.p_WB)),
            nv,
            int(base_velocity_start),
            *(a.ctypes.data for a in (R_WE, p_WE, J)),
        ]

    def com(self) -> None:
        """After :meth:`world`: the CoM of the bodies moving with the base into the
        ``p_WC`` buffer, from the mass matrix in the ``M`` buffer (both set by
        :meth:`use_com_buffers`): with v's base block (w_WB, v_WB) in world, M's
        (v_WB, w_WB) block is -m [p_WC - p_WB]x and its (v_WB, v_WB) block m I."""
        self._com_fn(*self._cargs)

    def use_com_buffers(self, M: np.ndarray, p_WC: np.ndarray, base_velocity_start: int) -> None:
        """Where :meth:`com` reads M (nv, nv) and writes p_WC (3) (C-contiguous)."""
        _check(M, (M.shape[0], M.shape[0]))
        _check(p_WC, (3,))
        self._cargs = [M.shape[0], int(base_velocity_start), M.ctypes.data]
        self._cargs += [self.p_WB.ctypes.data, p_WC.ctypes.data]

    @property
    def has_mass_matrix(self) -> bool:
        """Whether it was built with ``mass_matrix=True``."""
        return self._inertia_bodies is not None

    def read_inertias(self, context: Any) -> None:
        """The bodies' spatial inertias from ``context`` (once, and again whenever they
        change there: ``balancing.apply_model_error``); needs ``mass_matrix=True``."""
        assert self._inertia_bodies is not None
        for row, body in zip(self.inertia, self._inertia_bodies, strict=True):
            Mi = body.CalcSpatialInertiaInBodyFrame(context)
            I = Mi.CalcRotationalInertia()
            m = Mi.get_mass()
            row[0] = m
            row[1:4] = Mi.get_com()
            row[4:7] = I.get_moments()
            row[7:10] = I.get_products()

    def use_mass_buffers(self, M: np.ndarray, base_velocity_start: int) -> None:
        """Where :meth:`mass_matrix` writes M (nv, nv, C-contiguous float64)."""
        assert self._inertia_bodies is not None
        _check(M, (M.shape[0], M.shape[0]))
        self._margs = [
            self._nj,
            *(a.ctypes.data for a in (self.parent, self.qi, self.vcol)),
            *(a.ctypes.data for a in (self._work, self.inertia, self.reflected, self.base)),
            M.shape[0],
            int(base_velocity_start),
            self._cwork.ctypes.data,
            M.ctypes.data,
        ]

    def use_bias_buffers(self, nv: int, base_velocity_start: int) -> None:
        """Allocate :meth:`bias`'s buffers for a plant of ``nv`` velocities (the base's
        w_WB, v_WB from ``base_velocity_start``): ``bias_v`` (nv) in, ``bias_b`` (nv)
        and ``bias_A`` (k, 6) out; needs ``mass_matrix=True`` (the inertias)."""
        assert self._inertia_bodies is not None
        k, nj = self.k, self._nj
        self.bias_v, self.bias_b, self.bias_A = np.zeros(nv), np.zeros(nv), np.zeros((k, 6))
        self._bwork = np.zeros(21 * (nj + 1))
        head = [nj, *(a.ctypes.data for a in (self.parent, self.qi, self.vcol, self._work))]
        head += [self.inertia.ctypes.data, self.base.ctypes.data, nv, int(base_velocity_start)]
        head += [self.bias_v.ctypes.data, k, self.body.ctypes.data, self.p_BE.ctypes.data]
        self._bias_args = [*head, self._bwork.ctypes.data, self.bias_b.ctypes.data]
        self._bias_a = self.bias_A.ctypes.data

    def bias(self, frames: bool = True) -> None:
        """After :meth:`compute` (the poses at ``q``) and with ``base`` set: Drake's bias
        term C(q, v) v (``CalcBiasTerm``) at the velocity ``bias_v`` into ``bias_b`` and,
        with ``frames``, each frame's bias spatial acceleration (``Jdot v``, Drake's
        ``CalcBiasSpatialAcceleration``: angular, then translational, in world) into
        ``bias_A``; by Newton-Euler on the tree (:meth:`use_bias_buffers` first)."""
        self._bias_fn(*self._bias_args, self._bias_a if frames else None)

    def mass_matrix(self) -> None:
        """After :meth:`compute` (the poses at ``q``) and with ``base`` set: Drake's mass
        matrix (``CalcMassMatrix``, v = (w_WB, v_WB, joint rates)) of the bodies moving
        with the base, by the composite-rigid-body algorithm about the base origin, into
        the buffer of :meth:`use_mass_buffers`."""
        self._mass_fn(*self._margs)

    def use_buffers(
        self, R_BE: np.ndarray, p_BE: np.ndarray, w_BE: np.ndarray, v_BE: np.ndarray
    ) -> None:
        """Write the results into these (C-contiguous float64) arrays instead."""
        k = self.k
        for a, shape in ((R_BE, (k, 3, 3)), (p_BE, (k, 3)), (w_BE, (k, 3)), (v_BE, (k, 3))):
            _check(a, shape)
        self.R_BE, self.p_BE, self.w_BE, self.v_BE = R_BE, p_BE, w_BE, v_BE
        self._args2[3:] = [a.ctypes.data for a in (R_BE, p_BE, w_BE, v_BE)]
        if hasattr(self, "_wargs2"):  # :meth:`world` reads them too
            self._wargs2[1:3] = [R_BE.ctypes.data, p_BE.ctypes.data]
        if hasattr(self, "_bias_args"):  # ... and :meth:`bias` p_BE
            self._bias_args[12] = p_BE.ctypes.data


class DampedPinv:
    """The damped pseudo-inverse J^+ of (36) for an (m, n) matrix, applied without
    forming it (``core.torque.damped_pinv``'s two forms).

    Fill ``J``, call :meth:`factor`, then :meth:`apply` gives J^+ y and :meth:`apply_t`
    (J^+)^T g. With ``native`` (and the compiled kernel built) the damped Gram matrix is
    Cholesky-factored in C, else inverted in numpy; if it is singular (rho = 0 at a
    singular J) the SVD pseudo-inverse is used.
    """

    def __init__(self, m: int, n: int, native: bool = True) -> None:
        self.m, self.n, self.native = m, n, native
        self.J = np.zeros((m, n))
        s = min(m, n)
        self._L = np.zeros((s, s))
        self._y = np.zeros(max(m, n))
        self._out = np.zeros(max(m, n))
        self._work = np.zeros(max(m, n))
        self._lib = _load() if native else None
        self._mode = "native" if self._lib is not None else "inv"
        self._M: np.ndarray | None = None  # A^-1 ("inv") or J^+ itself ("svd")
        self._p = [a.ctypes.data for a in (self.J, self._L, self._y, self._out, self._work)]

    def factor(self, rho: float) -> None:
        """Factor J J^T + rho^2 I (J^T J + rho^2 I when J is tall)."""
        if self._lib is not None:
            ok = self._lib.pinv_factor(self.m, self.n, self._p[0], rho, self._p[1]) == 0
            self._mode = "native" if ok else "svd"
        else:
            J, s = self.J, min(self.m, self.n)
            A = (J @ J.T if self.m <= self.n else J.T @ J) + rho * rho * np.eye(s)
            # As the C factorization: singular when a Cholesky pivot is below 1e-12 of
            # its diagonal entry.
            try:
                L = np.linalg.cholesky(A)
                singular = bool(np.any(np.diag(L) ** 2 <= 1e-12 * np.diag(A)))
            except np.linalg.LinAlgError:
                singular = True
            self._mode = "svd" if singular else "inv"
            if not singular:
                self._M = np.linalg.inv(A)
        if self._mode == "svd":
            self._M = np.linalg.pinv(self.J)

    def apply(self, y: np.ndarray) -> np.ndarray:
        """J^+ y, (n,)."""
        return self._native_apply(y, False) if self._mode == "native" else self._numpy_apply(y)

    def apply_t(self, g: np.ndarray) -> np.ndarray:
        """(J^+)^T g, (m,)."""
        if self._mode == "native":
            return self._native_apply(g, True)
        return self._numpy_apply_t(g)

    def _native_apply(self, y: np.ndarray, transposed: bool) -> np.ndarray:
        assert self._lib is not None
        size_in, size_out = (self.n, self.m) if transposed else (self.m, self.n)
        self._y[:size_in] = y
        fn = self._lib.pinv_apply_t if transposed else self._lib.pinv_apply
        fn(self.m, self.n, *self._p)
        return self._out[:size_out].copy()

    def _numpy_apply(self, y: np.ndarray) -> np.ndarray:
        M, J = self._M, self.J
        assert M is not None
        if self._mode == "svd":
            return np.asarray(M @ y)
        return np.asarray(J.T @ (M @ y) if self.m <= self.n else M @ (J.T @ y))

    def _numpy_apply_t(self, g: np.ndarray) -> np.ndarray:
        M, J = self._M, self.J
        assert M is not None
        if self._mode == "svd":
            return np.asarray(M.T @ g)
        return np.asarray(M @ (J @ g) if self.m <= self.n else J @ (M @ g))


class DenseQp:
    """The compiled dual active-set QP solver (Goldfarb and Idnani 1983; ``tick.c``,
    ``tb_qp_solve``) for ``min 1/2 x^T H x + g^T x  s.t.  lo <= A x <= hi``, bounds
    beyond +-1e29 meaning none.

    Either :meth:`solve` on arrays (copied into buffers of its own), or
    :meth:`use_buffers` once and then :meth:`solve_bound` on those buffers (the kernel's
    workspace: nothing is converted or copied per call); the C function ``tb_qp_solve``
    takes its arguments in one struct (``tb_qp_args``). ``tol``: largest relative
    violation s / (1 + |bound|) accepted.
    """

    STATUS = {0: "optimal", 1: "infeasible", 2: "iteration limit", 3: "H not positive definite"}

    def __init__(self, n: int, m: int, tol: float = 1e-9) -> None:
        lib = _load()
        if lib is None:
            raise RuntimeError(f"DenseQp needs the compiled kernel ({status()})")
        self._lib, self.n, self.m = lib, n, m
        self.x = np.zeros(n)
        self._work = np.zeros(lib.qp_work_size(n))
        self._active = np.zeros(n + 1, dtype=np.int32)
        self._own = (np.zeros((n, n)), np.zeros(n), np.zeros((m, n)), np.zeros(m), np.zeros(m))
        self._args = _QpArgs(n=n, m=m, max_iter=10 * (n + 2 * m), tol=tol)
        self._args.x, self._args.work = self.x.ctypes.data, self._work.ctypes.data
        self._args.active = self._active.ctypes.data
        self._ref = ctypes.addressof(self._args)
        self._bound: tuple[np.ndarray, ...] | None = None

    @property
    def tol(self) -> float:
        """The largest relative violation accepted."""
        return float(self._args.tol)

    @property
    def max_iter(self) -> int:
        """Largest number of active-set changes (10 (n + 2 m) by default)."""
        return int(self._args.max_iter)

    @max_iter.setter
    def max_iter(self, value: int) -> None:
        self._args.max_iter = int(value)

    def use_buffers(
        self, H: np.ndarray, g: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> None:
        """Solve on these arrays from now on (C-contiguous float64, kept alive here)."""
        n, m = self.n, self.m
        for a, shape in ((H, (n, n)), (g, (n,)), (A, (m, n)), (lo, (m,)), (hi, (m,))):
            _check(a, shape)
        self._bound = (H, g, A, lo, hi)
        self._point(self._bound)

    def _point(self, arrays: tuple[np.ndarray, ...]) -> None:
        a = self._args
        a.H, a.g, a.A, a.lo, a.hi = (b.ctypes.data for b in arrays)

    @property
    def bound_to(self) -> np.ndarray | None:
        """The H that :meth:`use_buffers` bound (None before)."""
        return self._bound[0] if self._bound is not None else None

    def step(self) -> Step:
        """:meth:`solve_bound` as a program step (stopping unless optimal; the status and
        iterations are then in ``status`` and ``iterations``)."""
        if self._bound is None:
            raise ValueError("DenseQp.step: bind the buffers first (use_buffers)")
        return Step("qp", ptrs=[self._ref], keep=(self,), stop=True)

    @property
    def status(self) -> int:
        """The last solve's status (``STATUS``)."""
        return int(self._args.status)

    @property
    def iterations(self) -> int:
        """The last solve's active-set changes."""
        return int(self._args.iters)

    def solve_bound(self) -> tuple[int, int]:
        """Solve on the bound buffers into ``x``: (status, iterations)."""
        self._lib.qp_solve_args(self._ref)
        return self.status, self.iterations

    def solve(
        self, H: np.ndarray, g: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, int, int]:
        """(x, status, iterations) of one QP (infinite bounds allowed)."""
        H_, g_, A_, lo_, hi_ = self._own
        H_[:], g_[:], A_[:] = H, g, A
        np.clip(lo, -1e30, 1e30, out=lo_)
        np.clip(hi, -1e30, 1e30, out=hi_)
        self._point(self._own)
        try:
            st, it = self.solve_bound()
        finally:
            if self._bound is not None:
                self._point(self._bound)
        return self.x.copy(), st, it
