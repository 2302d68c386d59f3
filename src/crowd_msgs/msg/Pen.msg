# A personality on Eysenck's three factors (dimensionless; the named categories lie within |PEN| <= 0.7).
float64 p  # psychoticism
float64 e  # extraversion
float64 n  # neuroticism
