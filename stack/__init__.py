"""armstack.stack: control algorithms (numpy, scipy, osqp; never pydrake).

Conventions, shared by every public API:

* State ``x = [q, v]`` [nx], control ``u = tau`` [nu] (N·m).
* Arrays are time-first: ``xs [N+1, nx]``, ``us [N, nu]``, gains ``Ks [N, nu, nx]``.
* One feedback convention: ``u = u_ref - K @ (x - x_ref)`` (as Drake and
  python-control).  iLQR works with ``du = k + K dx`` inside and converts at its
  boundary.
"""
