"""The controllers: the common interface, PPC, PID, backstepping (TBC), the ANNC and its RBF
network, gain access, and the demands they track."""
