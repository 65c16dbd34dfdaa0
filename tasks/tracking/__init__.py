"""The PHC-style motion tracking task: config factory and its terms."""
