"""Control core: vehicle model, time-state form, reference, cost, solvers, controllers."""
