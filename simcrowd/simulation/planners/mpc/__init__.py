"""The chance-constrained MPC: its problem and settings (``model``), the planning logic shared by
both solvers (``core``: homotopy candidates, fallbacks, evasion), the OSQP real-time-iteration QP
(``qp``) and the IPOPT reference (``ipopt``)."""
