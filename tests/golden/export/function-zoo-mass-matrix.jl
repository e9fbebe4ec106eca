# function-zoo: Bead on a moving catenary, with every function of the expression language (a printer
# test)
# Exported by holocon 0.1.0 from function-zoo.yaml (holocon export --lang julia).
#
# Lagrangian L = (T - V) exp(mu t); equations of motion
#   d/dt dL/d(dot q) - dL/dq = exp(mu t) Q + sum_k lambda_k df_k/dq,
# constraints f_k(q, t) = 0 (index-1 form: J ddot(q) + c = 0).
#
# state (length 4): x, y, dot(x), dot(y)
# parameters p (length 5): m = 1.0, g = 9.81, a = 0.1, k = 0.5, c = 0.3
# mu: an argument (the file's value: 0.0)
# multipliers (length 1): lambda_1
# renamed in this code (keyword or name clash): k -> k_
#
# form: mass-matrix; at every call [M -J^T; J 0] [ddot(q); Lambda] = [F; -c] is solved
#   and lambda_k = Lambda_k exp(mu t). Valid at any state.
#
# include("FILE.jl"); then rhs(t, state, mu, p), multipliers(t, state, mu, p) and
# residuals(t, state, p) -> (f, J dot(q) + df/dt), with vectors of Float64.

"""[ddot(q); Lambda]: the solution of [M -J^T; J 0] x = [F; -c]."""
function linear_system(t, state, mu, p)
    aug_matrix = zeros(3, 3)
    aug_rhs = zeros(3)
    euler_e = exp(1.0)
    x = state[1]
    x_dot = state[3]
    y_dot = state[4]
    m = p[1]
    g = p[2]
    a = p[3]
    k_ = p[4]
    c = p[5]
    w0 = sinh(x)
    w1 = x .^ 2
    w2 = x / 5
    w3 = sin(x)
    w4 = cos(x)
    w5 = exp(-w1)
    w6 = x .^ 4
    w7 = 4 * w1
    w8 = w6 + w7 + 4
    w9 = 1 ./ w8
    w10 = m .* mu
    w11 = w2 + 1
    w12 = x / 3
    aug_matrix[1, 1] = m
    aug_matrix[1, 3] = w0
    aug_matrix[2, 2] = m
    aug_matrix[2, 3] = -1
    aug_matrix[3, 1] = -w0
    aug_matrix[3, 2] = 1
    aug_rhs[1] = -c .* tanh(x_dot) - c .* sign(x_dot) / 10 - c .* tan(w12) ./ (3 * cos(w12)) + c ./ (5 * sin(w11) .* tan(w11)) - euler_e .* k_ .* w2 - k_ .* x ./ sqrt(w1 + 1) - w1 .* sign(x) / 100 - w10 .* x_dot + w3 .* w5 + 2 * w4 .* w5 .* x - w4 ./ (w3 + 2) - x .* abs(x) / 50 + 2 * x ./ (w6 .* w9 + w7 .* w9 + w8 + 4 * w9) - tan(x / 6) .^ 2 / 6 - cosh(w2) / 5 + tanh(x) .^ 2 / 3 - 17 // 36 + 1 ./ (36 * tan(x / 4 + 1) .^ 2) - 1 ./ (7 * w1 + 7) + 1 ./ (11 * sqrt(1 - w1 / 121)) - 1 ./ (9 * sqrt(1 - w1 / 81))
    aug_rhs[2] = -g .* m - w10 .* y_dot
    aug_rhs[3] = -pi ^ 2 * a .* sin(pi * t) + x_dot .^ 2 .* cosh(x)
    solution = aug_matrix \ aug_rhs
    return solution
end

"""d(state)/dt = [dot(q); ddot(q)] at time t."""
function rhs(t, state, mu, p)
    solution = linear_system(t, state, mu, p)
    return vcat(state[3:4], solution[1:2])
end

"""lambda_1..lambda_m at time t: Lambda_k exp(mu t)."""
function multipliers(t, state, mu, p)
    return linear_system(t, state, mu, p)[3:3] .* exp(mu * t)
end

"""(f_k(q, t), J dot(q) + df_k/dt): both vanish on the constraint manifold."""
function residuals(t, state, p)
    pos_residual = zeros(1)
    vel_residual = zeros(1)
    x = state[1]
    y = state[2]
    x_dot = state[3]
    y_dot = state[4]
    a = p[3]
    w0 = pi * t
    pos_residual[1] = -a .* sin(w0) + y - cosh(x) + 1
    vel_residual[1] = -pi * a .* cos(w0) - x_dot .* sinh(x) + y_dot
    return (pos_residual, vel_residual)
end
