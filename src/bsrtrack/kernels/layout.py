"""Field tables of the flat kernel vectors: one table per vector, names checked.

The kernels read flat ``float64`` vectors (parameters, state, outputs,
trace rows) at integer offsets, which numba folds into constants.  Each
vector is described once, by a `Layout`: an ordered table of named fields.
From it come

- the index constants the kernels use, looked up by name
  (``KP, KD = ADRC_CHANNEL.at("kp kd")``), so reordering a table moves every
  constant with it;
- packing by name (`Layout.pack`): every field must be given and no
  unknown name is accepted, so a field added to a table cannot be left at a
  silent zero;
- the column names of traces and metrics (`Layout.names`).

Where a kernel relies on the order of fields (it loops over a block of
consecutive fields, such as the four propeller forces or the TD/ESO
internals copied into a trace row), `Layout.block` checks the order at
import and raises `LayoutError`, a real exception that ``python -O`` does
not remove.
"""

import numpy as np

__all__ = ["Layout", "LayoutError", "require"]


class LayoutError(RuntimeError):
    """A kernel vector's field table contradicts what a kernel relies on."""


def require(condition, message):
    """Raise `LayoutError` with ``message`` unless ``condition`` (not an ``assert``)."""
    if not condition:
        raise LayoutError(message)


class Layout:
    """An ordered table of the named fields of one flat kernel vector.

    Parameters
    ----------
    name : str
        What the vector is (for messages).
    fields : iterable
        In order: a name (one slot), ``(name, n)`` (``n`` slots, the first at
        ``name``), or ``(name, layout)`` (a block with another layout's
        fields, flattened as ``name_field``).

    Examples
    --------
    >>> ch = Layout("channel", "kp kd")
    >>> cp = Layout("params", ["type", ("x", ch), ("y", ch)])
    >>> cp.names
    ('type', 'x_kp', 'x_kd', 'y_kp', 'y_kd')
    >>> cp.at("x y")
    (1, 3)
    """

    def __init__(self, name, fields):
        if isinstance(fields, str):
            fields = fields.split()
        self.name = name
        self._offset = {}
        self._width = {}
        names = []
        for f in fields:
            if isinstance(f, str):
                fname, width, sub = f, 1, None
            else:
                fname, spec = f
                sub = spec if isinstance(spec, Layout) else None
                width = spec.size if sub is not None else int(spec)
            require(fname not in self._offset, f"{name}: field {fname!r} appears twice")
            require(width >= 1, f"{name}: field {fname!r} has width {width}")
            self._offset[fname] = len(names)
            self._width[fname] = width
            if sub is not None:
                for sname in sub.names:
                    full = f"{fname}_{sname}"
                    require(full not in self._offset, f"{name}: field {full!r} appears twice")
                    self._offset[full] = len(names) + sub[sname]
                    self._width[full] = 1
                names.extend(f"{fname}_{s}" for s in sub.names)
            elif width == 1:
                names.append(fname)
            else:
                names.extend(f"{fname}[{i}]" for i in range(width))
        self.names = tuple(names)
        self.size = len(names)

    def __getitem__(self, field):
        try:
            return self._offset[field]
        except KeyError:
            raise LayoutError(f"{self.name} has no field {field!r}; fields: "
                              f"{', '.join(self._offset)}") from None

    def __contains__(self, field):
        return field in self._offset

    def __len__(self):
        return self.size

    def __repr__(self):
        return f"<Layout {self.name!r}: {self.size} slots>"

    def at(self, fields):
        """Offsets of the fields named (a space-separated string), in that order."""
        return tuple(self[f] for f in fields.split())

    def block(self, fields, start=None):
        """Offset of the first of ``fields``, checking they are consecutive in that order.

        For kernels that loop over a block (``out[O_F1 + i]``).  ``start``,
        when given, is where the block must begin.
        """
        names = fields.split() if isinstance(fields, str) else list(fields)
        first = self[names[0]]
        for i, f in enumerate(names):
            require(self[f] == first + i,
                    f"{self.name}: kernels read {' '.join(names)} as consecutive fields, "
                    f"but {f!r} is at {self[f]}, not {first + i}")
        if start is not None:
            require(first == start, f"{self.name}: block {names[0]}.. must start at {start}, "
                                    f"starts at {first}")
        return first

    def pack(self, values, out=None):
        """A vector with every field filled by name from the mapping ``values``.

        A block field (``(name, layout)``) may be given whole, as a sequence
        of its width, or field by field as ``name_field``.  Missing and
        unknown names raise `LayoutError`.
        """
        slots = [None] * self.size  # a list: packing runs per run of a batch, keep it cheap
        for key, value in values.items():
            i = self[key]
            w = self._width[key]
            if w == 1:
                require(slots[i] is None, f"{self.name}: {key!r} given twice")
                slots[i] = value
            else:
                require(len(value) == w, f"{self.name}: {key!r} needs {w} values, "
                                         f"got {len(value)}")
                for j, v in enumerate(value):
                    require(slots[i + j] is None, f"{self.name}: {key!r} given twice")
                    slots[i + j] = v
        if None in slots:
            missing = [n for n, v in zip(self.names, slots, strict=True) if v is None]
            raise LayoutError(f"{self.name}: no value for {', '.join(missing)}")
        if out is None:
            return np.array(slots, dtype=np.float64)
        require(len(out) >= self.size, f"{self.name}: vector of {len(out)} < {self.size} slots")
        out[:self.size] = slots
        return out

    def unpack(self, vec):
        """``{name: value}`` of a vector, one entry per slot (`names`)."""
        return {n: float(vec[i]) for i, n in enumerate(self.names)}
