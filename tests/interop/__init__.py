"""MDPs and demonstrations from Gymnasium, seals and imitation."""
