"""Contact with rigid parametric cutting tools by penalty (seed §3, eqs. 36–41; docs/contact.md).

A tool is not meshed: :class:`pfemx.tools.CuttingTool` gives, at any point, the signed gap g
[mm] (> 0 outside the tool), the outward normal n = ∇g and the Hessian ∇∇g = ∂n/∂x [1/mm].
At every Newton iterate k (a hook run before assembly, like the return map) the kernel is
evaluated at the current positions of the boundary particles, x_k = xₙ + Δu_k, with the tool
at its position at the end of the step, and stored in P1 (vertex) functions g_k, n_k, H_k
together with a copy Δu_k of the iterate. With δu = Δu − Δu_k the residual is

    g = g_k + n_k·δu,   n = n_k + H_k δu,
    R_c = −∫_Γ κ ⟨−g⟩ n·η dA                                     (37–39, seed g_N = −g)

integrated with the vertex rule on the boundary facets, so the constraint acts particle by
particle with the contributory area A_I as weight (eq. 41). At δu = 0 its value is the exact
nodal force κ A_I ⟨−g⟩ n and ``ufl.derivative`` gives κ A_I H(−g)(n⊗n − ⟨−g⟩ ∇∇g), the
consistent tangent of eq. (40) with the tip curvature: since every coefficient is refreshed at
every iterate, Newton is exact. The penalty per unit area is κ = ``penalty_factor`` · E / h_min
[N/mm³] by default, as for the walls (:mod:`pfemx.effects.contact`).

The tool is rigid and defined by the scene (its tip moves as tip + velocity·t), so the
particles carry nothing for it: after a PFEM regeneration the effect is rebuilt with the same
h_min (κ must not jump) and put back at the time it had.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import ufl

from .._dolfinx import MPI, PETSc, fem, mesh
from ..regions import node_to_vertex
from ..tools import CuttingTool
from .contact import _min_edge

__all__ = ["Tools", "cutting_tool"]


def cutting_tool(tool) -> CuttingTool:
    """The geometry kernel of a scene's :class:`~pfemx.scene.schema.Tool` at t = 0."""
    return CuttingTool(radius=tool.radius, rake_angle=tool.rake_angle, flank_angle=tool.flank_angle, tip=tool.tip,
                       cutting_direction=tool.cutting_direction, feed_direction=tool.feed_direction,
                       width=tool.width, inclination=tool.inclination)


def _node_map(V: fem.FunctionSpace, m: mesh.Mesh) -> np.ndarray:
    """Geometry node → dof block of a P1 space (the cell dofmaps pair them one to one)."""
    out = np.empty(m.geometry.x.shape[0], dtype=np.int32)
    out[m.geometry.dofmaps[0].ravel()] = V.dofmap.list.ravel()
    return out


class _Term:
    """One tool: its kernel, facet group, boundary particles, iterate coefficients and residual parts."""

    def __init__(self, tool, group: int, nodes: np.ndarray, kappa: float, spaces, m: mesh.Mesh):
        V1, V3, V33 = spaces
        self.tool, self.group, self.nodes, self.kappa = tool, group, nodes, kappa
        self.shape = self.now = cutting_tool(tool)
        self.g = fem.Function(V1, name=f"gap_{tool.name}")
        self.g.x.array[:] = 1.0  # no contact until the first refresh
        self.n = fem.Function(V3, name=f"normal_{tool.name}")
        self.H = fem.Function(V33, name=f"hessian_{tool.name}")
        self.kc = fem.Constant(m, PETSc.ScalarType(kappa))
        self.c = np.asarray(self.shape.cutting_direction)
        self.f = np.asarray(self.shape.feed_direction)


class Tools:
    """Penalty terms of every declared tool; ``forces()`` gives the contact force on each [N]."""

    def __init__(self, mech, registry: dict, h_min: float | None = None):
        self.mech = mech
        m = mech.mesh
        tdim, fdim = m.topology.dim, m.topology.dim - 1
        for d0, d1 in ((fdim, tdim), (fdim, 0), (tdim, 0)):
            m.topology.create_connectivity(d0, d1)
        all_facets = mesh.exterior_facet_indices(m.topology)
        # a regenerated mesh keeps the penalty of the initial one (κ must not jump at a remesh)
        self.h_min = _min_edge(m) if h_min is None else h_min
        E = mech.scene.material.E
        V1 = fem.functionspace(m, ("Lagrange", 1))
        V33 = fem.functionspace(m, ("Lagrange", 1, (3, 3)))
        self._maps = (_node_map(V1, m), mech.g2v, _node_map(V33, m))
        self.du_k = fem.Function(mech.Vu, name="du_iterate")  # Δu_k, shared by the tools
        v2n = np.empty(m.topology.index_map(0).size_local + m.topology.index_map(0).num_ghosts, dtype=np.int32)
        n2v = node_to_vertex(m)
        v2n[n2v] = np.arange(len(n2v), dtype=np.int32)
        f2v = m.topology.connectivity(fdim, 0).array.reshape(-1, 3)
        self.terms = []
        for tool in mech.scene.tools:
            facets = mech.facets[tool.region] if tool.region is not None else all_facets
            nodes = np.unique(v2n[f2v[facets].ravel()]) if len(facets) else np.empty(0, np.int32)
            kappa = tool.penalty if tool.penalty is not None else tool.penalty_factor * E / self.h_min
            self.terms.append(_Term(tool, mech.boundary.request(facets), nodes, kappa, (V1, mech.Vu, V33), m))
        self._force_forms = None
        self.update(mech.scene.time.start)
        registry["contact_tools"] = len(self.terms)
        registry["tool_gap"], registry["tool_hessian"] = V1, V33

    # ---------------------------------------------------------------- time and iterate
    def update(self, t_new: float):
        """Put every tool at its position at the end of the step, tip + velocity·t_new [mm]."""
        self.t = t_new
        for term in self.terms:
            term.now = dataclasses.replace(term.shape, tip=term.tool.tip_at(t_new))

    def positions(self) -> np.ndarray:
        """Current particle positions xₙ + Δu at the geometry nodes (n, 3) [mm]."""
        mech = self.mech
        x = mech.mesh.geometry.x
        if mech.kinematics == "linear":  # the mesh stays at the reference configuration
            x = x + mech.nodal(mech.U.x.array, 3)
        return x + mech.nodal(mech.w.x.array[mech.u_map], 3)

    def refresh(self):
        """Hook before assembly: the kernel at the iterate's particle positions → g_k, n_k, H_k, Δu_k.

        Every rank evaluates its owned and ghost nodes (the kernel is pointwise), so nothing
        needs a scatter.
        """
        self.du_k.x.array[:] = self.mech.w.x.array[self.mech.u_map]
        x = self.positions()
        m1, m3, m33 = self._maps
        for term in self.terms:
            p = term.now.closest_point(x[term.nodes])
            term.g.x.array[m1[term.nodes]] = p.gap
            term.n.x.array.reshape(-1, 3)[m3[term.nodes]] = p.normal
            term.H.x.array.reshape(-1, 9)[m33[term.nodes]] = p.hessian.reshape(-1, 9)

    # ---------------------------------------------------------------- weak form
    def _linearized(self, term):
        """(g, n) of the particles to first order about the iterate, as UFL."""
        du, _ = self.mech.split(self.mech.w)
        d = du - self.du_k
        return term.g + ufl.dot(term.n, d), term.n + ufl.dot(term.H, d)

    @staticmethod
    def _pressure(term, g):
        """κ⟨−g⟩ [MPa]; a particle touching the tool (g = 0) is active in the tangent, so that the
        first iterate of a body resting on a tool has its contact stiffness (the value is the same)."""
        return term.kc * ufl.conditional(ufl.le(g, 0.0), -g, 0.0)

    def _ds(self, group):
        # vertex rule: the penalty acts particle by particle (seed §3), weight A_I (eq. 41)
        return self.mech.boundary.measure(group, {"quadrature_degree": 1, "quadrature_rule": "vertex"})

    def residual(self):
        """Σ −∫ κ⟨−g⟩ n·η dA over the tools (eqs. 37–39)."""
        v, _ = self.mech.split(ufl.TestFunction(self.mech.W))
        R = 0
        for term in self.terms:
            g, n = self._linearized(term)
            R += -self._pressure(term, g) * ufl.dot(n, v) * self._ds(term.group)
        return R

    # ---------------------------------------------------------------- measures
    def forces(self) -> dict[str, float]:
        """Contact force on each tool at the converged state [N] (call before the commit).

        F = −∫ κ⟨−g⟩ n dA (the workpiece pushes the tool along −n), its components Fx, Fy, Fz
        and Fc = F·c, Ff = F·f along the tool's cutting and feed directions.
        """
        comm = self.mech.mesh.comm
        if self._force_forms is None:
            self._force_forms = []
            for term in self.terms:
                g, n = self._linearized(term)
                self._force_forms.append([fem.form(-self._pressure(term, g) * n[i] * self._ds(term.group))
                                          for i in range(3)])
        self.refresh()
        out = {}
        for term, forms in zip(self.terms, self._force_forms):
            F = np.array([comm.allreduce(fem.assemble_scalar(f), op=MPI.SUM) for f in forms], dtype=float)
            name = term.tool.name
            out.update({f"Fx_{name}": F[0], f"Fy_{name}": F[1], f"Fz_{name}": F[2],
                        f"Fc_{name}": float(F @ term.c), f"Ff_{name}": float(F @ term.f)})
        return {k: float(v) for k, v in out.items()}

    def penetration(self) -> float:
        """Largest penetration −g of a checked particle into any tool [mm] (0 when none penetrates)."""
        x = self.positions()
        pen = 0.0
        for term in self.terms:
            if len(term.nodes):
                pen = max(pen, float(-term.now.signed_distance(x[term.nodes]).min()))
        return float(self.mech.mesh.comm.allreduce(pen, op=MPI.MAX))

    @staticmethod
    def columns(scene) -> list[str]:
        """History columns of the tools' forces."""
        return [f"F{c}_{t.name}" for t in scene.tools for c in ("x", "y", "z", "c", "f")]
