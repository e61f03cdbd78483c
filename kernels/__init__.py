"""Device code of warp-sphdem: Warp ``@wp.func`` / ``@wp.kernel`` modules only, one per stage of the step.

Installed as ``warp_sphdem.kernels`` (setuptools ``package-dir``). Host orchestration lives in
``warp_sphdem``; each host module's device code sits here under the same name.
"""
