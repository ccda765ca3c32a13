//! The simulated bench: SO-101 kinematics and servo dynamics, three assistive tasks, software
//! rendered cameras, a scripted demonstrator driving the leader, and fault injection.
