"""uvms.controller: performance functions, error transforms, the PPC law, redundancy tasks, filters, baselines, design assistant."""
