// Stands in for Pinocchio's own pinocchio/src/algorithm/constrained-dynamics-derivatives.hxx when csrc/contact_node.cpp is compiled (setup.py
// puts this directory first on the include path): that file holds the definitions of the algorithm's templates,
// which libpinocchio_default.so already exports for double (the instantiations Pinocchio's Python bindings use).
// Without the definitions g++ cannot instantiate them again and calls the library's; with them it does, despite
// the extern template declarations (the functions are inline): 2.5 minutes and 3.5 GB for one file instead of
// 25 seconds and 1.2 GB. Intentionally empty otherwise.
