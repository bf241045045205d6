"""Small complex linear algebra on CasADi SX expressions (real and imaginary parts).

Used for frequency responses of the symbolic controller on the H-infinity grid.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["CMat"]


class CMat:
    """A complex matrix ``re + i im`` of SX expressions."""

    def __init__(self, re, im=None):
        self.re = ca.SX(re)
        self.im = ca.SX(im) if im is not None else ca.SX.zeros(*self.re.shape)

    @property
    def shape(self):
        return self.re.shape

    def __add__(self, other: CMat) -> CMat:
        return CMat(self.re + other.re, self.im + other.im)

    def __sub__(self, other: CMat) -> CMat:
        return CMat(self.re - other.re, self.im - other.im)

    def __matmul__(self, other: CMat) -> CMat:
        a, b, c, d = self.re, self.im, other.re, other.im
        return CMat(ca.mtimes(a, c) - ca.mtimes(b, d), ca.mtimes(a, d) + ca.mtimes(b, c))

    def hermitian_product(self, other: CMat) -> CMat:
        """``self @ other`` for a product known to be Hermitian (``G @ G.H()``, or two
        commuting Hermitian matrices such as powers of one): the upper triangle computed,
        the lower one its conjugate mirror (half the operations of ``@``)."""
        n = self.shape[0]
        a, b, c, d = self.re, self.im, other.re, other.im
        re = [[None] * n for _ in range(n)]
        im = [[None] * n for _ in range(n)]
        for i in range(n):
            for j in range(i, n):
                re[i][j] = ca.dot(a[i, :].T, c[:, j]) - ca.dot(b[i, :].T, d[:, j])
                im[i][j] = ca.dot(a[i, :].T, d[:, j]) + ca.dot(b[i, :].T, c[:, j])
                if j > i:
                    re[j][i], im[j][i] = re[i][j], -im[i][j]
            im[i][i] = ca.SX(0)
        return CMat(
            ca.vertcat(*[ca.horzcat(*row) for row in re]),
            ca.vertcat(*[ca.horzcat(*row) for row in im]),
        )

    def scale(self, s) -> CMat:
        return CMat(self.re * s, self.im * s)

    def H(self) -> CMat:
        """Conjugate transpose."""
        return CMat(self.re.T, -self.im.T)

    def trace_re(self):
        return ca.trace(self.re)

    @staticmethod
    def eye(n: int) -> CMat:
        return CMat(ca.SX.eye(n), ca.SX.zeros(n, n))

    def solve(self, rhs: CMat) -> CMat:
        """``self^-1 rhs`` by Gaussian elimination without pivoting (small matrices; the
        structural zeros of banded matrices are kept, so a tridiagonal solve is O(n))."""
        n = self.shape[0]
        m = rhs.shape[1]
        Ar = [[self.re[i, j] for j in range(n)] for i in range(n)]
        Ai = [[self.im[i, j] for j in range(n)] for i in range(n)]
        Br = [[rhs.re[i, j] for j in range(m)] for i in range(n)]
        Bi = [[rhs.im[i, j] for j in range(m)] for i in range(n)]

        def cdiv(xr, xi, yr, yi):
            den = yr * yr + yi * yi
            return (xr * yr + xi * yi) / den, (xi * yr - xr * yi) / den

        def nz(x):
            return not (isinstance(x, ca.SX) and x.is_zero())

        for k in range(n):
            pr, pi = Ar[k][k], Ai[k][k]
            for i in range(k + 1, n):
                if not (nz(Ar[i][k]) or nz(Ai[i][k])):
                    continue
                fr, fi = cdiv(Ar[i][k], Ai[i][k], pr, pi)
                for j in range(k + 1, n):
                    if nz(Ar[k][j]) or nz(Ai[k][j]):
                        Ar[i][j] = Ar[i][j] - (fr * Ar[k][j] - fi * Ai[k][j])
                        Ai[i][j] = Ai[i][j] - (fr * Ai[k][j] + fi * Ar[k][j])
                for j in range(m):
                    Br[i][j] = Br[i][j] - (fr * Br[k][j] - fi * Bi[k][j])
                    Bi[i][j] = Bi[i][j] - (fr * Bi[k][j] + fi * Br[k][j])
                Ar[i][k] = ca.SX(0)
                Ai[i][k] = ca.SX(0)
        Xr = [[None] * m for _ in range(n)]
        Xi = [[None] * m for _ in range(n)]
        for i in reversed(range(n)):
            for j in range(m):
                tr, ti = Br[i][j], Bi[i][j]
                for k in range(i + 1, n):
                    if nz(Ar[i][k]) or nz(Ai[i][k]):
                        tr = tr - (Ar[i][k] * Xr[k][j] - Ai[i][k] * Xi[k][j])
                        ti = ti - (Ar[i][k] * Xi[k][j] + Ai[i][k] * Xr[k][j])
                Xr[i][j], Xi[i][j] = cdiv(tr, ti, Ar[i][i], Ai[i][i])
        return CMat(
            ca.vertcat(*[ca.horzcat(*row) for row in Xr]),
            ca.vertcat(*[ca.horzcat(*row) for row in Xi]),
        )
