"""Small 3-vector and 3x3 rotation algebra on tuples, compiled with numba.

Tuples keep the model's right-hand side free of heap allocation: numba keeps them in
registers. A vector is ``(x, y, z)``; a matrix is a 9-tuple, row-major.
"""

from __future__ import annotations

import math

from numba import njit

JIT = {"cache": True, "fastmath": False, "nogil": True}


@njit(**JIT)
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(**JIT)
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(**JIT)
def scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


@njit(**JIT)
def axpy(s, a, b):
    """s * a + b"""
    return (s * a[0] + b[0], s * a[1] + b[1], s * a[2] + b[2])


@njit(**JIT)
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(**JIT)
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(**JIT)
def rigid(w, r):
    """w x (w x r): the centripetal part of a rigid-body point acceleration."""
    return cross(w, cross(w, r))


@njit(**JIT)
def matvec(R, v):
    return (R[0] * v[0] + R[1] * v[1] + R[2] * v[2],
            R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2])


@njit(**JIT)
def matTvec(R, v):
    """R^T v"""
    return (R[0] * v[0] + R[3] * v[1] + R[6] * v[2],
            R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
            R[2] * v[0] + R[5] * v[1] + R[8] * v[2])


@njit(**JIT)
def matmul(A, B):
    return (A[0] * B[0] + A[1] * B[3] + A[2] * B[6],
            A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
            A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
            A[3] * B[0] + A[4] * B[3] + A[5] * B[6],
            A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
            A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
            A[6] * B[0] + A[7] * B[3] + A[8] * B[6],
            A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
            A[6] * B[2] + A[7] * B[5] + A[8] * B[8])


@njit(**JIT)
def col(R, k):
    return (R[k], R[3 + k], R[6 + k])


@njit(**JIT)
def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return (1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)


@njit(**JIT)
def rot_y(b):
    c, s = math.cos(b), math.sin(b)
    return (c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)


@njit(**JIT)
def rot_z(g):
    c, s = math.cos(g), math.sin(g)
    return (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


@njit(**JIT)
def inertia_apply(R, d, w):
    """R diag(d) R^T w: a body's principal inertia d (body axes) applied to w (outer axes)."""
    b = matTvec(R, w)
    return matvec(R, (d[0] * b[0], d[1] * b[1], d[2] * b[2]))
