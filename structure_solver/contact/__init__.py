"""Particle-based contact between members and with walls (METHOD.md section 2, Omura 2024).

The surface layer of each member's particle lattice carries the contact (``particles``); a
cell-grid broad phase (``grid``) finds the touching pairs; a spring-dashpot normal force with
regularised Coulomb friction (``law``, ``forces``) acts on them and on the walls (``walls``);
``ContactModel`` (``model``) lumps the particle forces to nodal loads by eqs 31-34
(``structure_solver.lumping``), so any ``BeamSolver`` takes them as external loads
(``structure_solver.stepping``).  ``params`` is the scene table (standard library only), so
this package imports nothing heavy on ``import structure_solver.contact``.
"""
