"""Prototype of the preconditioner comparison in BENCHMARKS.md entry 8 (needs scipy, not a
dependency): dumps the PPE of the MPS-Basic dam break after N steps and counts CG iterations
with Jacobi, SSOR and two-level variants.  Usage: python benchmarks/precond_prototype.py L0 N"""
import sys

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from taichi_mps import backend
from taichi_mps.app.bench import CASES
backend.init(arch="cpu", precision="f64")
from taichi_mps.solver.simulation import Simulation
l0=float(sys.argv[1]); nsteps=int(sys.argv[2])
c=[c for c in CASES if c.name=="mpsbasic_2d" and abs(c.l0-l0)<1e-12][0]
x,kind,p,lo,hi=c.make()
sim=Simulation(x,kind,p,lo,hi)
for _ in range(nsteps): sim.step()
# state after a full step; rebuild system as in step: redo explicit etc? simply use last system stored
ppe=sim.ppe; nl=sim.nlist
start=nl.start.to_numpy(); nsol=ppe.n_pair.to_numpy(); nbr=nl.nbr.to_numpy(); w=ppe.w_pair.to_numpy()
act=ppe.active.to_numpy().astype(bool); dg=ppe.diag.to_numpy(); rhs=ppe.rhs.to_numpy()
X=sim.state.x.to_numpy()
N=len(act); rows=[];cols=[];vals=[]
for i in range(N):
    if act[i]:
        rows.append(i);cols.append(i);vals.append(dg[i])
        for k in range(start[i],start[i]+nsol[i]):
            rows.append(i);cols.append(nbr[k]);vals.append(-ppe.lap_coef*w[k])
A=sp.csr_matrix((vals,(rows,cols)),shape=(N,N))
idx=np.nonzero(act)[0]; A=A[idx][:,idx].tocsr(); b=rhs[idx]; Xa=X[idx]
n=len(idx); D=A.diagonal()
print("n",n,"nnz",A.nnz)
def pcg(Minv, tol=1e-8, maxit=5000):
    x=np.zeros(n); r=b.copy(); z=Minv(r); d=z.copy(); rz=r@z; bb=b@b; it=0
    while r@r>tol*tol*bb and it<maxit:
        q=A@d; al=rz/(d@q); x+=al*d; r-=al*q; z=Minv(r); rz2=r@z; d=z+rz2/rz*d; rz=rz2; it+=1
    return it
print("jacobi", pcg(lambda r: r/D))
L=sp.tril(A,-1).tocsr(); U=sp.triu(A,1).tocsr()
def ssor(r,w=1.7):
    Dw=sp.diags(D/w)
    y=spl.spsolve_triangular((Dw+L).tocsr(), r, lower=True)
    return spl.spsolve_triangular((Dw+U).tocsr(), Dw@y, lower=False)
print("ssor1.7", pcg(ssor))
for H in (2.0, 3.1, 4.0, 6.2):
    h=H*l0
    cc=np.floor((Xa-Xa.min(0))/h).astype(int)
    key=cc[:,0]*100000+cc[:,1]
    u,agg=np.unique(key, return_inverse=True)
    Z=sp.csr_matrix((np.ones(n),(np.arange(n),agg)),shape=(n,len(u)))
    E=(Z.T@A@Z).tocsc(); lu=spl.splu(E)
    add=lambda r: r/D + Z@lu.solve(Z.T@r)
    def mult(r):
        z=r/D*0.7
        z+=Z@lu.solve(Z.T@(r-A@z))
        z+=(r-A@z)/D*0.7
        return z
    def multgs(r):
        z=spl.spsolve_triangular((sp.diags(D)+L).tocsr(), r, lower=True)
        z+=Z@lu.solve(Z.T@(r-A@z))
        z+=spl.spsolve_triangular((sp.diags(D)+U).tocsr(), r-A@z, lower=False)
        return z
    # deflation (A-DEF1 style: M^-1 P + Z E^-1 Z^T where P=I-AZE^-1Z^T)
    def adef2(r):
        # A-DEF2: P^T M^-1 r + Q r, Q=Z E^-1 Z^T, P^T = I - Q A
        Qr=Z@lu.solve(Z.T@r)
        y=(r-A@Qr)/D
        y=y - Z@lu.solve(Z.T@(A@y))
        return y+Qr
    print(f"H={H} l0: coarse {len(u)}  additive", pcg(add), " jacobi-2grid", pcg(mult), " gs-2grid", pcg(multgs), " adef2", pcg(adef2))
