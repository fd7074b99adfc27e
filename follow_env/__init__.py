"""follow-env: the patent person-following controller, its pymunk world and Gymnasium env."""
