"""Plain physics functions (numpy in, numpy out): vehicle, powertrain, efficiency, limits,
thermal networks, tyres, throttle."""
