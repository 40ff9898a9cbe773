"""analysis: whether a loop is stable before running it: the linearised closed loop, its poles and margins.

The closed loop of :mod:`maglev_bringup.offline.simulation` is linearised numerically about its hover: the
one-step map F(x) of the loop's state (``ClosedLoop.checkpoint``, flattened by :mod:`maglev_common.state`) is
the stages' own kernels, called through ``ClosedLoop.restore`` and one control step, and its Jacobian
A = dF/dx is taken by central differences. No formula of the paper is written here a second time.

=================  ==========================================================================
``lti``            discrete-time LTI tools on (sparse) matrices: spectral radius, dominant poles as
                   s = ln(z)/T, the loop broken at one input, gain margins by bisection, frequency
                   responses and delay margins (python-control's ``stability_margins``)
``linearise``      the operating point (the hover at 2 mm, noise off), the one-step map F and its
                   Jacobian; which part of the loop an eigenvector lives in
``stability``      ``maglev stability``: the verdict, the dominant poles, the margins at the plant input
``predict``        ``maglev stability --sweep``: every point of a shipped sweep, and its agreement with a
                   sweep's ``points.csv``
``tune``           ``maglev tune``: a law's k_p, k_d, input gain and filter cutoff chosen by a stated
                   criterion on the margins, without simulation (the law's rows of A affine in the gains)
``figures``        ``maglev stability --sweep --figure``: the dominant pole over a sweep's grid (PNG;
                   matplotlib imported when a figure is drawn)
=================  ==========================================================================

Layer: above ``offline/`` (and ``results``, ``config``, ``scenarios``, ``errors``), beside ``sweep/``, whose
``points`` it uses to build a sweep's points; no rclpy. Only ``cli`` imports it.
"""
