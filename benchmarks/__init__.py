"""Benchmarks of rh-ddp against Crocoddyl, and its scaling with horizon and vertices: ``python -m benchmarks``.

Crocoddyl is a benchmark dependency only (``pip install ".[bench]"``); rh-ddp itself never imports it.
"""
