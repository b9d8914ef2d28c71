"""Optional body-photometry metadata of a dataset (card v1.1): the reflectance law of the target, so that
replay's limb-offset correction need not estimate it from the images.

Stored as ``DatasetInfo.extra`` entries (the ``opnav.extra`` metadata record), all strings:

    photometry.law          one of opnav.photometry.LAWS ("lambert", "lommel_seeliger", "lunar_lambert",
                            "minnaert", "hapke")
    photometry.<parameter>  the law's parameters by their ``ReflectanceLaw`` field names, decimal numbers
                            (``photometry.lunar_lambert_L = "mcewen"`` for McEwen's L(α)); omitted ones
                            take the library's defaults
    photometry.h_function   Hapke only, optional: the H function the law is stated with, "2002" or "1981"
                            (``ReflectanceLaw.h_function``); omitted, it is left open (the correction then
                            carries the change between the two as a consider term)

A dataset without ``photometry.law`` has no stated law (replay then estimates it from each image).
"""

from __future__ import annotations

from opnav.photometry import H_APPROXIMATIONS, LAW_PARAMETERS, ReflectanceLaw

PREFIX = "photometry."
LAW_KEY = PREFIX + "law"
H_FUNCTION_KEY = PREFIX + "h_function"
MCEWEN = "mcewen"


def law_metadata(law: ReflectanceLaw) -> dict[str, str]:
    """The ``extra`` entries that state ``law``."""
    out = {LAW_KEY: law.name}
    for name, value in law.parameters().items():
        out[PREFIX + name] = MCEWEN if value is None else repr(float(value))
    if law.h_function is not None:
        out[H_FUNCTION_KEY] = law.h_function
    return out


def law_from_metadata(extra: dict[str, str], *, source: str = "dataset") -> ReflectanceLaw | None:
    """The law the ``extra`` entries state, None when they state none.

    Raises
    ------
    ValueError
        An unknown law, a parameter the law does not have, or a value that is not a number in range;
        the message names the key and ``source``.
    """
    if LAW_KEY not in extra:
        stray = sorted(k for k in extra if k.startswith(PREFIX))
        if stray:
            raise ValueError(f"{source}: {', '.join(stray)} given without {LAW_KEY}")
        return None
    name = extra[LAW_KEY]
    if name not in LAW_PARAMETERS:
        raise ValueError(f"{source}: {LAW_KEY} = {name!r} is not one of {', '.join(LAW_PARAMETERS)}")
    params: dict[str, float | str | None] = {}
    for key, text in extra.items():
        if not key.startswith(PREFIX) or key == LAW_KEY:
            continue
        if key == H_FUNCTION_KEY:
            if name != "hapke" or text not in H_APPROXIMATIONS:
                raise ValueError(f"{source}: {key} = {text!r} applies to the 'hapke' law only, as one of "
                                 f"{', '.join(map(repr, H_APPROXIMATIONS))} (the law is {name!r})")
            params["h_function"] = text
            continue
        p = key[len(PREFIX):]
        if p not in LAW_PARAMETERS[name]:
            raise ValueError(f"{source}: {key} does not apply to the {name!r} law (its parameters: "
                             f"{', '.join(LAW_PARAMETERS[name]) or 'none'})")
        if p == "lunar_lambert_L" and text == MCEWEN:
            params[p] = None
            continue
        try:
            params[p] = float(text)
        except ValueError:
            raise ValueError(f"{source}: {key} = {text!r} is not a number") from None
    try:
        return ReflectanceLaw(name, **params)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


__all__ = ["H_FUNCTION_KEY", "LAW_KEY", "law_from_metadata", "law_metadata"]
