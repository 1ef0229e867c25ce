"""Observables of a run: flows through the exits, their statistics and error bars, and
segregation measures.  Numpy only, on the records the engine returns."""
