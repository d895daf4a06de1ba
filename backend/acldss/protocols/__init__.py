"""Simulated clinical tests and motions built on the knee engine."""
