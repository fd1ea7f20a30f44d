"""Recording a fleet to Rerun: the recorder, its blueprint, rotation and repair of .rrd files,
3-D bodies, a finished simulation fed as a live run would be."""
